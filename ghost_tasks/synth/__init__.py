"""Synthetic dashcam clips with exact ground truth: the default data set and the benchmarks' truth.

A vehicle follows a kinematic bicycle model through a street canyon (textured asphalt, lane
markings, curbs, verges, sidewalks, facades on both sides); a camera rigidly mounted at a known
height films it. Each frame is ray cast per pixel against the ground plane and the two facade
walls, and coloured from world-fixed, mip-mapped procedural textures, so SIFT features stay put
from frame to frame and distant texture does not shimmer.

Conventions: the world frame is the (un-pitched) vehicle frame at frame 0 with its origin at the
camera centre: x right, y down, z forward, so the ground is the plane y = camera_height. Poses
follow COLMAP, p_c = R p_w + t. Steering and yaw are positive towards +x (a right turn).

Modules, in the order a clip is made: `config` (SynthConfig, RoadLayout, SynthTruth),
`kinematics` (speed, path, poses: `plan_clip`), `textures`, `scene`, `rays`, `render`
(`render_clip`), `truth` (`truth_masks`) and `clip` (`write_synthetic_clip`: the one that
writes files). The names below are the public ones.
"""

from ghost_tasks.synth.clip import write_synthetic_clip
from ghost_tasks.synth.config import TURNS, RoadLayout, SynthConfig, SynthTruth
from ghost_tasks.synth.kinematics import plan_clip
from ghost_tasks.synth.render import render_clip
from ghost_tasks.synth.truth import truth_masks

__all__ = [
    "TURNS",
    "RoadLayout",
    "SynthConfig",
    "SynthTruth",
    "plan_clip",
    "render_clip",
    "truth_masks",
    "write_synthetic_clip",
]
