"""The parts of ``experiments/mujoco_recordings.py``: the toy filmed by MuJoCo, truth kept apart.

- ``toy``: the toy's numbers (from gyrofit), its stickers and outline
- ``rotations``: quaternions and the study's Euler angles
- ``scene``, ``wood``, ``mjcf``: what is in the room, the table's texture, the MJCF model
- ``camera_paths``, ``camera``: where the camera is and how it moves; the pinhole camera
- ``physics``: the motion in MuJoCo and the study's 8-state
- ``exposure``: the frame times and their sub-frames
- ``renderer``: one case's model and its pictures
- ``sensor``: a frame's sub-frames into its 8-bit picture (gain, vignetting, shake, noise)
- ``video``, ``truth``: the mp4 file and the truth file beside it
- ``recording``: one recording, from the physics to both files
- ``cases``: the named recordings
- ``checks``: the self-checks

MuJoCo renders headless with OSMesa unless ``MUJOCO_GL`` says otherwise; it is set here, before
any part imports ``mujoco``.
"""

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")
