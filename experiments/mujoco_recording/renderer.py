"""One case's MuJoCo model and renderer: the pictures of the toy at given states."""

from __future__ import annotations

import pathlib
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from .camera import Camera, camera_for
from .mjcf import PIXEL_PITCH_M, SPOKE_COPIES, build_xml
from .scene import scene_setup

if TYPE_CHECKING:
    from .cases import Case
    from .toy import Toy


class CaseRenderer:
    """One case's camera, scene, MJCF model and MuJoCo renderer (close it when done)."""

    def __init__(self, case: Case, toy: Toy, texdir: pathlib.Path):
        self.case, self.toy = case, toy
        self.camera, self.pose = camera_for(case)
        self.scene = scene_setup(case, toy)
        self.xml = build_xml(case, toy, self.scene, self.camera, texdir)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        W, H = case.size
        self.renderer = mujoco.Renderer(self.model, H, W)
        self.cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "cam")
        geom = lambda name: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
        n = self.scene["spokes"]
        self.spoke_ids = np.array(
            [[geom(f"spoke_{k}_{m}") for m in range(SPOKE_COPIES)] for k in range(n)]
        )
        self.spoke_base = 2 * np.pi * np.arange(n) / n
        self.spoke_radius = float(np.linalg.norm(self.model.geom_pos[self.spoke_ids[0, 0]]))
        self.spoke_mat = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_MATERIAL, "spoke")

    def set_spokes(self, turn):
        """Spread each spoke's copies over ``turn`` rad (the rotor's turn during one sub-frame).

        Each copy is 1 / SPOKE_COPIES opaque, so a spinning rotor's spokes blur smoothly as on a
        real camera's sensor; with ``turn`` = 0 the copies coincide and the spokes are opaque.
        """
        frac = (np.arange(SPOKE_COPIES) + 0.5) / SPOKE_COPIES - 0.5
        angles = self.spoke_base[:, None] + turn * frac[None, :]
        ids = self.spoke_ids.ravel()
        a = angles.ravel()
        self.model.geom_pos[ids] = np.stack(
            [self.spoke_radius * np.cos(a), self.spoke_radius * np.sin(a), 0 * a], -1
        )
        self.model.geom_quat[ids] = np.stack([np.cos(a / 2), 0 * a, 0 * a, np.sin(a / 2)], -1)
        self.model.mat_rgba[self.spoke_mat, 3] = 1.0 / SPOKE_COPIES if turn else 1.0

    def place_camera(self, camera: Camera):
        """Put the model's camera where ``camera`` is (its R and t; the intrinsics stay)."""
        # MuJoCo's camera axes (columns): x right, y up, z backwards.
        axes = np.stack([camera.R[0], -camera.R[1], -camera.R[2]], axis=1)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, axes.ravel())
        self.model.cam_quat[self.cam_id] = quat
        self.model.cam_pos[self.cam_id] = -camera.R.T @ camera.t

    def close(self):
        self.renderer.close()

    def render(self, qpos, segmentation=False, jitter=(0.0, 0.0), spoke_turn=0.0, camera=None):
        """RGB uint8, row 0 at the top; with ``segmentation``, the stickers' geom ids (-1: none).

        ``jitter`` (px) moves the picture by a fraction of a pixel (the principal point moves):
        the sub-frames of one frame use mean-zero jitters, which anti-aliases their average.
        ``camera``: the model's camera is moved there first (None: it stays where it is).
        """
        if camera is not None:
            self.place_camera(camera)
        # MuJoCo's principal offset moves the picture the other way, in both image axes.
        self.model.cam_intrinsic[self.cam_id, 2:] = -np.asarray(jitter) * PIXEL_PITCH_M
        self.set_spokes(spoke_turn)
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        if not segmentation:
            self.renderer.update_scene(self.data, camera=self.cam_id)
            return self.renderer.render()
        option = mujoco.MjvOption()  # the stickers (geom group 1) alone: nothing hides them
        option.geomgroup[:] = 0
        option.geomgroup[1] = 1
        self.renderer.update_scene(self.data, camera=self.cam_id, scene_option=option)
        self.renderer.enable_segmentation_rendering()
        try:
            seg = self.renderer.render()
        finally:
            self.renderer.disable_segmentation_rendering()
        return np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
