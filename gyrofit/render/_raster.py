"""OpenCV rasterisation: painter's algorithm over culled, depth-sorted quads with Phong shading.

All per-vertex and per-face work is vectorised with NumPy; only the final ``cv2.fillConvexPoly``
runs per visible face (far to near, sub-pixel coordinates with 4 fractional bits). Back faces are
culled by their projected winding, which is exact for the closed surfaces of the scene. Faces are
small (a few pixels to tens of pixels), so sorting by their centres' depth gives correct occlusion
except within a face's width where two surfaces meet.

The floor and backdrop never hide anything (the camera is above the floor and the backdrop lies
beyond the floor), so they are drawn once per camera into a background image that each frame
starts from.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np
from equinox import Module, field

from .._errors import InputError
from ..camera import Camera, to_camera
from ._lighting import LIGHTINGS, Lighting
from ._mesh import BODY_NAMES, Part

if TYPE_CHECKING:  # array shapes in annotations only
    from jaxtyping import Float, Int, UInt8

STUDIO = LIGHTINGS["studio"]

SUBPIXEL_BITS = 4
_SUBPIXEL = float(1 << SUBPIXEL_BITS)
NEAR_PLANE_M = 1e-3
FLOOR_TILE_M = 0.05
FLOOR_HALF_SIZE_M = 1.5


class Scene(Module):
    """All parts in one set of arrays, grouped by body (``world``, ``frame``, ``rotor``).

    Attributes:
        vertices: every part's corners in its body's coordinates, metres.
        quads: vertex indices per face (into ``vertices``).
        normals: outward unit normal per face, body coordinates.
        base_bgr, ambient, diffuse, specular, shininess: per-face material.
        face_part: index into ``part_names`` per face.
        part_names: names of the parts (``marker:NAME`` for markers).
        vertex_ranges, face_ranges: ``(start, stop)`` of each body's vertices and faces.
        floor_z: height of the floor, metres (below O).
    """

    vertices: Float[np.ndarray, "n 3"]
    quads: Int[np.ndarray, "m 4"]
    normals: Float[np.ndarray, "m 3"]
    base_bgr: Float[np.ndarray, "m 3"]
    ambient: Float[np.ndarray, " m"]
    diffuse: Float[np.ndarray, " m"]
    specular: Float[np.ndarray, " m"]
    shininess: Float[np.ndarray, " m"]
    face_part: Int[np.ndarray, " m"]
    part_names: tuple = field(static=True)
    vertex_ranges: tuple = field(static=True)
    face_ranges: tuple = field(static=True)
    floor_z: float = field(static=True)

    @property
    def n_faces(self) -> int:
        return int(self.quads.shape[0])


def build_scene(parts: list[Part], floor_z: float) -> Scene:
    """Concatenate parts into a :class:`Scene`, grouped by body in ``BODY_NAMES`` order."""
    ordered = [p for body in BODY_NAMES for p in parts if p.body == body]
    verts, quads, normals, face_part = [], [], [], []
    material = {k: [] for k in ("base_bgr", "ambient", "diffuse", "specular", "shininess")}
    vertex_ranges, face_ranges = [], []
    n_v = n_f = 0
    for body in BODY_NAMES:
        v0, f0 = n_v, n_f
        for part in (p for p in ordered if p.body == body):
            index = ordered.index(part)
            m = part.quads.shape[0]
            verts.append(part.vertices)
            quads.append(part.quads + n_v)
            normals.append(part.normals)
            face_part.append(np.full(m, index))
            material["base_bgr"].append(np.broadcast_to(np.asarray(part.bgr, float), (m, 3)))
            for key in ("ambient", "diffuse", "specular", "shininess"):
                material[key].append(np.full(m, getattr(part, key)))
            n_v += part.vertices.shape[0]
            n_f += m
        vertex_ranges.append((v0, n_v))
        face_ranges.append((f0, n_f))
    cat = lambda xs: np.ascontiguousarray(np.concatenate(xs))  # noqa: E731
    return Scene(
        vertices=cat(verts),
        quads=cat(quads),
        normals=cat(normals),
        base_bgr=cat(material["base_bgr"]),
        ambient=cat(material["ambient"]),
        diffuse=cat(material["diffuse"]),
        specular=cat(material["specular"]),
        shininess=cat(material["shininess"]),
        face_part=cat(face_part),
        part_names=tuple(p.name for p in ordered),
        vertex_ranges=tuple(vertex_ranges),
        face_ranges=tuple(face_ranges),
        floor_z=float(floor_z),
    )


def scaled_camera(camera: Camera, factor: int) -> Camera:
    """The same camera on a ``factor`` times finer pixel grid (for supersampling)."""
    if factor == 1:
        return camera
    K = camera.K.copy()
    K[0, 0] *= factor
    K[1, 1] *= factor
    K[0, 2] = (K[0, 2] + 0.5) * factor - 0.5  # pixel centres stay at integer coordinates
    K[1, 2] = (K[1, 2] + 0.5) * factor - 0.5
    return Camera(
        K=K,
        R=camera.R,
        t=camera.t,
        dist=camera.dist,
        width=camera.width * factor,
        height=camera.height * factor,
        view=camera.view,
    )


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _clip_near(poly_cam: Float[np.ndarray, "k 3"], near: float) -> np.ndarray:
    """Clip a convex polygon (camera coordinates) to z >= near (Sutherland-Hodgman, one plane)."""
    out = []
    for i in range(len(poly_cam)):
        a, b = poly_cam[i], poly_cam[(i + 1) % len(poly_cam)]
        a_in, b_in = a[2] >= near, b[2] >= near
        if a_in:
            out.append(a)
        if a_in != b_in:
            s = (near - a[2]) / (b[2] - a[2])
            out.append(a + s * (b - a))
    return np.array(out).reshape(-1, 3)


def _fixed_point_pixels(camera: Camera, cam: Float[np.ndarray, "*k 3"]) -> np.ndarray:
    """Pixels of camera-coordinate points in front of the camera, in fixed point (int32 with
    ``SUBPIXEL_BITS`` fractional bits)."""
    uv = (cam[..., :2] / cam[..., 2:3]) * camera.K[[0, 1], [0, 1]] + camera.K[[0, 1], [2, 2]]
    # Far-away corners can overflow int32 in fixed point; OpenCV clips to the image anyway.
    uv = np.clip(uv, -1e5, 1e5)
    return np.round(uv * _SUBPIXEL).astype(np.int32)


def _fill_camera_polygon(img, camera: Camera, poly_cam, color) -> None:
    """Fill a convex polygon given in camera coordinates, clipped to the near plane."""
    cam = _clip_near(poly_cam, NEAR_PLANE_M)
    if len(cam) < 3:
        return
    cv2.fillConvexPoly(img, _fixed_point_pixels(camera, cam), color, cv2.LINE_AA, SUBPIXEL_BITS)


def _fill_world_polygon(img, camera: Camera, poly_world, bgr) -> None:
    _fill_camera_polygon(img, camera, to_camera(camera, poly_world), tuple(float(c) for c in bgr))


def render_background(
    camera: Camera, floor_z: float, shadow_radius_m: float = 0.0, lighting: Lighting = STUDIO
) -> UInt8[np.ndarray, "h w 3"]:
    """The static backdrop and tiled floor seen by ``camera`` (plus a soft contact shadow).

    Arguments:
        camera: the camera.
        floor_z: the floor's height, metres.
        shadow_radius_m: radius of a soft shadow around the origin's foot on the floor (0: none).
        lighting: the floor's and backdrop's tones (the colour cast is applied by the caller).

    Returns:
        A ``height x width`` BGR image.
    """
    h, w = camera.height, camera.width
    top, bottom = (np.asarray(c, float) for c in lighting.backdrop_bgr)
    ramp = np.linspace(0.0, 1.0, h)[:, None, None]
    img = np.ascontiguousarray(
        np.broadcast_to((1 - ramp) * top + ramp * bottom, (h, w, 3)).astype(np.uint8)
    )
    n = int(round(FLOOR_HALF_SIZE_M / FLOOR_TILE_M))
    edges = np.linspace(-FLOOR_HALF_SIZE_M, FLOOR_HALF_SIZE_M, 2 * n + 1)
    # Every tile's corners (tile (i, j) at row 2n i + j) in camera coordinates at once; the
    # tiles are then filled one by one in that order (their anti-aliased edges overlap).
    i, j = (a.ravel() for a in np.meshgrid(np.arange(2 * n), np.arange(2 * n), indexing="ij"))
    xs = np.stack([edges[i], edges[i + 1], edges[i + 1], edges[i]], axis=1)
    ys = np.stack([edges[j], edges[j], edges[j + 1], edges[j + 1]], axis=1)
    tiles = to_camera(camera, np.stack([xs, ys, np.full_like(xs, floor_z)], axis=-1))
    depth = tiles[..., 2] >= NEAR_PLANE_M
    whole = depth.all(axis=1)
    pixels = _fixed_point_pixels(camera, np.where(whole[:, None, None], tiles, 1.0))
    colors = [tuple(float(c) for c in bgr) for bgr in lighting.floor_bgr]
    for k in np.flatnonzero(depth.any(axis=1)):
        color = colors[(i[k] + j[k]) % 2]
        if whole[k]:
            cv2.fillConvexPoly(img, pixels[k], color, cv2.LINE_AA, SUBPIXEL_BITS)
        else:  # crosses the near plane
            _fill_camera_polygon(img, camera, tiles[k], color)
    if shadow_radius_m > 0:
        shade = np.zeros((h, w), np.float32)
        angles = np.linspace(0, 2 * np.pi, 48, endpoint=False)
        for scale, weight in ((1.25, 0.10), (1.0, 0.12), (0.8, 0.14)):
            ring = np.stack(
                [
                    scale * shadow_radius_m * np.cos(angles),
                    scale * shadow_radius_m * np.sin(angles),
                    np.full_like(angles, floor_z),
                ],
                -1,
            )
            layer = np.zeros((h, w), np.float32)
            _fill_world_polygon(layer, camera, ring, (1.0,))
            shade += weight * layer
        blur = max(1.0, 0.01 * w)
        shade = cv2.GaussianBlur(shade, (0, 0), blur)
        img = (img.astype(np.float32) * (1.0 - shade[..., None])).astype(np.uint8)
    return img


def _cast(image, gain) -> np.ndarray:
    """The picture under a colour cast (per-channel gain)."""
    if tuple(gain) == (1.0, 1.0, 1.0):
        return image
    cast = image.astype(np.float32) * np.asarray(gain, np.float32)
    return np.clip(np.rint(cast), 0, 255).astype(np.uint8)


def floor_homography(source: Camera, target: Camera, floor_z: float) -> Float[np.ndarray, "3 3"]:
    """The map of pixels of the floor plane ``z = floor_z`` seen by ``source`` to the same floor
    points' pixels in ``target`` (both pinhole cameras without a lens)."""

    def plane(camera):  # floor coordinates (x, y, 1) -> pixel (homogeneous)
        R, t = np.asarray(camera.R, float), np.asarray(camera.t, float)
        return np.asarray(camera.K, float) @ np.stack([R[:, 0], R[:, 1], floor_z * R[:, 2] + t], 1)

    return plane(target) @ np.linalg.inv(plane(source))


def _light_directions(camera: Camera, lighting: Lighting) -> Float[np.ndarray, "2 3"]:
    """The key and fill lights' directions (fixed in the world) in the camera's coordinates."""
    return np.stack([camera.R @ _unit(lighting.key), camera.R @ _unit(lighting.fill)])


class Rasterizer(Module):
    """Draws a :class:`Scene` through one camera, pose by pose.

    Attributes:
        scene: the meshes.
        camera: the output camera.
        supersample: render on a finer grid and average down (1 = off).
        lighting: lights, colour cast, floor and backdrop.
        background: the static floor and backdrop at the render resolution.
        shadow_radius_m: the soft contact shadow's radius on the floor, metres.
    """

    scene: Scene
    camera: Camera
    supersample: int = field(static=True)
    lighting: Lighting
    background: UInt8[np.ndarray, "h w 3"]
    shadow_radius_m: float = field(static=True)
    _render_camera: Camera
    _light_cam: Float[np.ndarray, "2 3"]

    def __init__(
        self,
        scene: Scene,
        camera: Camera,
        supersample: int = 1,
        shadow_radius_m: float = 0.0,
        lighting: Lighting = STUDIO,
    ):
        if supersample not in (1, 2, 3, 4):
            raise InputError(f"supersample must be 1, 2, 3 or 4, got {supersample!r}")
        self.scene = scene
        self.camera = camera
        self.supersample = int(supersample)
        self.lighting = lighting
        self.shadow_radius_m = float(shadow_radius_m)
        self._render_camera = scaled_camera(camera, self.supersample)
        background = render_background(
            self._render_camera, scene.floor_z, shadow_radius_m, lighting
        )
        self.background = _cast(background, lighting.gain)
        self._light_cam = _light_directions(camera, lighting)

    def moved(self, camera: Camera) -> Rasterizer:
        """The same scene, supersampling and lighting through another camera."""
        return Rasterizer(
            self.scene, camera, self.supersample, self.shadow_radius_m, lighting=self.lighting
        )

    def render(
        self, body_rotations: Float[np.ndarray, "3 3 3"], labels: bool = False
    ) -> tuple[UInt8[np.ndarray, "h w 3"], UInt8[np.ndarray, "h w"] | None]:
        """Draw one pose.

        Arguments:
            body_rotations: orientation in {0} of each body in ``BODY_NAMES`` order (world = I,
                frame = 0_3R, rotor = 0_3R Rz(delta)); all bodies share the origin O.
            labels: also return, per pixel, 1 + the index of the part seen there (0: background).

        Returns:
            ``(image, labels or None)`` at the camera's resolution.
        """
        return self._draw(
            body_rotations, self._render_camera, self._light_cam, self.background, labels
        )

    def render_near(
        self, camera: Camera, body_rotations: Float[np.ndarray, "3 3 3"]
    ) -> UInt8[np.ndarray, "h w 3"]:
        """Draw one pose through ``camera``, a camera of the same image size close to this one's
        (a moving camera during one exposure): the toy drawn through it (lit by the same lights,
        fixed in the world), on this background moved as the floor moves between the two
        cameras (:func:`floor_homography`; the picture's edge repeats its last pixels where the
        move uncovers them).

        Returns:
            The image at the camera's resolution.
        """
        cam = scaled_camera(camera, self.supersample)
        H = floor_homography(self._render_camera, cam, self.scene.floor_z)
        background = cv2.warpPerspective(
            self.background,
            H,
            (cam.width, cam.height),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        return self._draw(
            body_rotations, cam, _light_directions(camera, self.lighting), background, False
        )[0]

    def _draw(self, body_rotations, cam: Camera, light_cam, background, labels: bool):
        """Draw one pose through the render-resolution camera ``cam`` onto ``background``."""
        scene = self.scene
        Rc = cam.R
        verts = np.empty_like(scene.vertices)
        normals = np.empty_like(scene.normals)
        for b, ((v0, v1), (f0, f1)) in enumerate(zip(scene.vertex_ranges, scene.face_ranges)):
            M = Rc @ body_rotations[b]
            verts[v0:v1] = scene.vertices[v0:v1] @ M.T
            normals[f0:f1] = scene.normals[f0:f1] @ M.T
        verts += cam.t
        z = verts[:, 2]
        if z.min() <= NEAR_PLANE_M:
            raise InputError(
                "the camera is too close: part of the gyroscope is behind it "
                "(increase the distance)"
            )
        fx, fy, cx, cy = cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]
        uv = np.empty((verts.shape[0], 2))
        uv[:, 0] = verts[:, 0] / z * fx + cx
        uv[:, 1] = verts[:, 1] / z * fy + cy
        poly = uv[scene.quads]  # (m, 4, 2)
        x, y = poly[..., 0], poly[..., 1]
        signed_area = np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)
        # Counter-clockwise seen from outside is negative in image coordinates (y points down).
        visible = np.flatnonzero(signed_area < -1e-9)
        centres = verts[scene.quads[visible]].mean(axis=1)
        order = visible[np.argsort(-centres[:, 2], kind="stable")]
        centres = centres[np.argsort(-centres[:, 2], kind="stable")]

        n = normals[order]
        view = -centres / np.linalg.norm(centres, axis=1, keepdims=True)
        key, fill = light_cam
        fill_strength = self.lighting.fill_strength
        lambert = np.maximum(n @ key, 0.0) + fill_strength * np.maximum(n @ fill, 0.0)
        half = key + view
        half /= np.linalg.norm(half, axis=1, keepdims=True)
        spec = np.maximum(np.sum(n * half, axis=1), 0.0) ** scene.shininess[order]
        color = (
            scene.base_bgr[order] * (scene.ambient[order] + scene.diffuse[order] * lambert)[:, None]
        )
        color += (255.0 * scene.specular[order] * spec)[:, None]
        color *= np.asarray(self.lighting.gain, float)
        color = np.clip(np.rint(color), 0, 255).astype(np.int32).tolist()

        img = background.copy()
        points = np.rint(poly[order] * _SUBPIXEL).astype(np.int32)
        fill_poly = cv2.fillConvexPoly
        line, bits = cv2.LINE_8, SUBPIXEL_BITS
        label_img = None
        if labels:
            label_img = np.zeros(img.shape[:2], np.uint8)
            ids = (scene.face_part[order] + 1).tolist()
            for p, c, i in zip(points, color, ids):
                fill_poly(img, p, c, line, bits)
                fill_poly(label_img, p, i, line, bits)
        else:
            for p, c in zip(points, color):
                fill_poly(img, p, c, line, bits)
        if self.supersample > 1:
            size = (self.camera.width, self.camera.height)
            img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
            if label_img is not None:
                label_img = cv2.resize(label_img, size, interpolation=cv2.INTER_NEAREST)
        return img, label_img
