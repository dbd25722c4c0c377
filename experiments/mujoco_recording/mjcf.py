"""The MJCF model of one case: the toy, pedestal, table, walls, lights and camera.

Look: a brass spoked rotor, a chrome frame (horizontal and vertical rings, rod, knobs, struts), a
tower pedestal, a wooden table (wood grain generated with NumPy, tileable), walls, a headlight and
one or two lights whose places and colours vary per case, shadows. Markers as a lab sticks them:
``tip`` (magenta ball on the top knob, {3} (0, 0, h_rod), radius 1.35 R_sph) and ``ring`` (green
ball on the horizontal ring, {3} (0, R_maj_H_tor, L), radius 2.5 R_min_H_tor), their colours a few
degrees of hue and some saturation off the pure ones, some glossy.
"""

from __future__ import annotations

import math
import pathlib
from typing import TYPE_CHECKING

import cv2
import mujoco
import numpy as np

from .camera import Camera, camera_for
from .physics import MAX_STEP_S
from .scene import PIVOT_HEIGHT_M, WALLS, scene_setup
from .wood import WOODS, wood_texture

if TYPE_CHECKING:
    from .cases import Case
    from .toy import Toy

PIXEL_PITCH_M = 1e-5  # the MJCF camera's nominal pixel size (only focal / pitch matters)
SPOKE_COPIES = 4  # translucent copies of each spoke per sub-frame: the spinning rotor's blur


def torus_mesh(major, minor, n_u, n_v):
    """(vertices, normals, faces) of a ring torus about z, faces counter-clockwise from outside."""
    u = np.linspace(0, 2 * np.pi, n_u, endpoint=False)
    v = np.linspace(0, 2 * np.pi, n_v, endpoint=False)
    U, V = np.meshgrid(u, v, indexing="ij")
    normals = np.stack([np.cos(V) * np.cos(U), np.cos(V) * np.sin(U), np.sin(V)], -1)
    verts = np.stack(
        [(major + minor * np.cos(V)) * np.cos(U), (major + minor * np.cos(V)) * np.sin(U)], -1
    )
    verts = np.concatenate([verts, (minor * np.sin(V))[..., None]], -1)
    i, j = np.meshgrid(np.arange(n_u), np.arange(n_v), indexing="ij")
    idx = lambda a, b: (a % n_u) * n_v + (b % n_v)  # noqa: E731
    a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
    faces = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]).reshape(-1, 3)
    return verts.reshape(-1, 3), normals.reshape(-1, 3), faces


def _nums(a, fmt="{:.7g}"):
    return " ".join(fmt.format(v) for v in np.asarray(a).ravel())


def build_xml(case: Case, toy: Toy, scene, camera: Camera, texdir: pathlib.Path) -> str:
    W, H = case.size
    L = toy.L
    wood_png = texdir / f"wood_{case.name}.png"
    wood = wood_texture(np.random.default_rng(scene["wood_seed"]), WOODS[scene["wood"]])
    cv2.imwrite(str(wood_png), wood[..., ::-1])

    def mesh(name, major, minor, n_u, n_v):
        v, n, f = torus_mesh(major, minor, n_u, n_v)
        return (
            f'<mesh name="{name}" vertex="{_nums(v)}" normal="{_nums(n, "{:.5f}")}" '
            f'face="{_nums(f, "{:d}")}"/>'
        )

    # Camera in MuJoCo's convention: x right, y up, looking along -z.
    R = camera.R
    xyaxes = _nums(np.concatenate([R[0], -R[1]]), "{:.12g}")
    cam_pos = _nums(-R.T @ camera.t, "{:.12g}")
    fovy = math.degrees(2 * math.atan(H / 2 / camera.K[1, 1]))

    head = scene["headlight"]
    light_xml = []
    for i, light in enumerate(scene["lights"]):
        pos = np.asarray(light["pos"])
        direction = -pos / np.linalg.norm(pos)
        extra = f'cutoff="{light["cutoff"]}" exponent="12"' if light["kind"] == "spot" else ""
        light_xml.append(
            f'<light name="light{i}" type="{light["kind"]}" pos="{_nums(pos)}" '
            f'dir="{_nums(direction)}" diffuse="{_nums(light["diffuse"])}" '
            f'specular="{_nums(light["specular"])}" '
            f'castshadow="{"true" if light["castshadow"] else "false"}" {extra}/>'
        )

    mk = scene["markers"]

    def sticker_mat(name):
        r, g, b = mk[name]["rgb_float"]
        if mk[name]["glossy"]:
            return f'rgba="{r:.4f} {g:.4f} {b:.4f} 1" specular="0.7" shininess="0.85"'
        return f'rgba="{r:.4f} {g:.4f} {b:.4f} 1" specular="0.02" shininess="0.05"'

    ped = scene["pedestal"]
    ped_mat = (
        'rgba="0.05 0.05 0.055 1" specular="0.5" shininess="0.7"'
        if ped == "black"
        else 'rgba="0.50 0.51 0.53 1" specular="1" shininess="0.9"'
    )
    wall_rgb = _nums(WALLS[scene["wall"]])
    I_f, I_r = toy.I_frame, toy.I_rotor
    table_z = -PIVOT_HEIGHT_M
    rr, rt = toy.R_maj_rotor, toy.R_min_rotor
    hub_r, hub_half = 2.4 * toy.r_rot, 0.9 * rt
    spoke_in, spoke_out = hub_r * 0.9, rr - 0.8 * rt
    spokes = []
    mid = 0.5 * (spoke_in + spoke_out)
    for k in range(scene["spokes"]):
        a = 2 * math.pi * k / scene["spokes"]
        for m in range(SPOKE_COPIES):  # copies spread over a sub-frame's turn at render time
            spokes.append(
                f'<geom name="spoke_{k}_{m}" type="box" material="spoke" '
                f'pos="{mid * math.cos(a):.6g} {mid * math.sin(a):.6g} 0" '
                f'euler="0 0 {math.degrees(a):.6g}" '
                f'size="{0.5 * (spoke_out - spoke_in):.6g} {0.55 * rt:.6g} {0.22 * rt:.6g}"/>'
            )
    spokes = "\n              ".join(spokes)
    base_r, base_h = 0.024, 0.004
    col_r, cup_r = 0.0042, 0.0040
    cup_top = -0.3 * toy.R_sph
    rv, rh = toy.R_maj_v_tor, toy.R_maj_H_tor
    return f"""
<mujoco model="toy gyroscope ({case.name})">
  <compiler inertiafromgeom="false" angle="degree"/>
  <option gravity="0 0 {-toy.g}" integrator="RK4" timestep="{MAX_STEP_S}">
    <flag contact="disable" constraint="disable"/>
  </option>
  <statistic center="0 0 0.02" extent="0.15"/>
  <visual>
    <global offwidth="{W}" offheight="{H}" fovy="{fovy:.10g}"/>
    <quality shadowsize="2048" offsamples="0"/>
    <map znear="0.005" zfar="30" shadowclip="2" shadowscale="0.6"/>
    <headlight ambient="{head["ambient"]:.3f} {head["ambient"]:.3f} {head["ambient"]:.3f}"
               diffuse="{head["diffuse"]:.3f} {head["diffuse"]:.3f} {head["diffuse"]:.3f}"
               specular="0.15 0.15 0.15"/>
    <rgba haze="0.5 0.5 0.5 0"/>
  </visual>
  <asset>
    <texture name="wood" type="2d" file="{wood_png}"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.8 0.8 0.78" rgb2="0.5 0.5 0.5"
             width="64" height="64"/>
    <material name="wood" texture="wood" texrepeat="1.25 1.25" texuniform="true"
              specular="0.25" shininess="0.35" reflectance="{scene["table_reflectance"]:.3f}"/>
    <material name="wall" rgba="{wall_rgb} 1" specular="0.02" shininess="0.05"/>
    <material name="chrome" rgba="0.52 0.53 0.56 1" specular="1" shininess="0.6"/>
    <material name="brass" rgba="0.80 0.60 0.28 1" specular="0.85" shininess="0.7"/>
    <material name="spoke" rgba="0.74 0.55 0.26 {1 / SPOKE_COPIES}" specular="0.35"
              shininess="0.4"/>
    <material name="pedestal" {ped_mat}/>
    <material name="tip" {sticker_mat("tip")}/>
    <material name="ring" {sticker_mat("ring")}/>
    {mesh("ring_h", rh, toy.R_min_H_tor, 96, 10)}
    {mesh("ring_v", rv, toy.R_min_v_tor, 96, 10)}
    {mesh("rim", rr, rt, 96, 16)}
    {mesh("bevel", base_r, base_h / 2, 64, 10)}
  </asset>
  <default>
    <geom contype="0" conaffinity="0" group="0"/>
    <default class="sticker">
      <geom group="1"/>
    </default>
  </default>
  <worldbody>
    {chr(10).join(light_xml)}
    <camera name="cam" pos="{cam_pos}" xyaxes="{xyaxes}" resolution="{W} {H}"
            focalpixel="{float(camera.K[0, 0])!r} {float(camera.K[1, 1])!r}" principalpixel="0 0"
            sensorsize="{W * PIXEL_PITCH_M!r} {H * PIXEL_PITCH_M!r}"/>
    <geom name="table" type="plane" size="1.2 1.2 0.01" pos="0 0 {table_z}" material="wood"/>
    <geom type="plane" size="1.2 1 0.01" pos="1.2 0 {table_z + 1}" zaxis="-1 0 0" material="wall"/>
    <geom type="plane" size="1.2 1 0.01" pos="-1.2 0 {table_z + 1}" zaxis="1 0 0" material="wall"/>
    <geom type="plane" size="1.2 1 0.01" pos="0 1.2 {table_z + 1}" zaxis="0 -1 0" material="wall"/>
    <geom type="plane" size="1.2 1 0.01" pos="0 -1.2 {table_z + 1}" zaxis="0 1 0" material="wall"/>
    <geom name="base" type="cylinder" size="{base_r} {base_h / 2}"
          pos="0 0 {table_z + base_h / 2}" material="pedestal"/>
    <geom type="mesh" mesh="bevel" pos="0 0 {table_z + base_h / 2}" material="pedestal"/>
    <geom name="column" type="cylinder" fromto="0 0 {table_z + base_h} 0 0 {-0.006}"
          size="{col_r}" material="pedestal"/>
    <geom name="collar" type="cylinder" size="{col_r * 1.5} 0.0015"
          pos="0 0 {table_z + base_h + 0.0015}" material="pedestal"/>
    <geom name="cup" type="cylinder" fromto="0 0 -0.008 0 0 {cup_top}" size="{cup_r}"
          material="chrome"/>
    <body name="frame">
      <joint name="pivot" type="ball" pos="0 0 0" damping="{case.damping[1]:.10g}"/>
      <inertial pos="0 0 {L}" mass="{toy.m_frame!r}"
                diaginertia="{I_f[0]!r} {I_f[1]!r} {I_f[2]!r}"/>
      <geom name="rod" type="cylinder" fromto="0 0 0 0 0 {toy.h_rod}" size="{toy.r_rot}"
            material="chrome"/>
      <geom name="knob_bottom" type="sphere" size="{toy.R_sph}" material="chrome"/>
      <geom name="knob_top" type="sphere" size="{toy.R_sph}" pos="0 0 {toy.h_rod}"
            material="chrome"/>
      <geom name="ring_h" type="mesh" mesh="ring_h" pos="0 0 {L}" material="chrome"/>
      <geom name="ring_v" type="mesh" mesh="ring_v" pos="0 0 {L}" euler="90 0 0"
            material="chrome"/>
      <geom name="strut_p" type="capsule" fromto="{rv} 0 {L} {rh} 0 {L}"
            size="{1.3 * toy.R_min_H_tor}" material="chrome"/>
      <geom name="strut_m" type="capsule" fromto="{-rv} 0 {L} {-rh} 0 {L}"
            size="{1.3 * toy.R_min_H_tor}" material="chrome"/>
      <geom name="boss_top" type="cylinder" size="{2.0 * toy.r_rot} 0.0018"
            pos="0 0 {L + rv}" material="chrome"/>
      <geom name="boss_bottom" type="cylinder" size="{2.0 * toy.r_rot} 0.0018"
            pos="0 0 {L - rv}" material="chrome"/>
      <geom name="marker_tip" type="sphere" size="{mk["tip"]["radius_m"]}"
            pos="{_nums(mk["tip"]["position_m"])}" material="tip" class="sticker"/>
      <geom name="marker_ring" type="sphere" size="{mk["ring"]["radius_m"]}"
            pos="{_nums(mk["ring"]["position_m"])}" material="ring" class="sticker"/>
      <body name="rotor" pos="0 0 {L}">
        <joint name="bearing" type="hinge" axis="0 0 1" damping="{case.damping[0]:.10g}"/>
        <inertial pos="0 0 0" mass="{toy.m_rotor!r}"
                  diaginertia="{I_r[0]!r} {I_r[1]!r} {I_r[2]!r}"/>
        <geom name="rim" type="mesh" mesh="rim" material="brass"/>
        <geom name="hub" type="cylinder" size="{hub_r} {hub_half}" material="brass"/>
        {spokes}
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def build_model(case: Case, toy: Toy, texdir: pathlib.Path) -> mujoco.MjModel:
    """The case's MuJoCo model: its scene, the camera at the case's pose."""
    return mujoco.MjModel.from_xml_string(
        build_xml(case, toy, scene_setup(case, toy), camera_for(case)[0], texdir)
    )
