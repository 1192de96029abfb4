#!/usr/bin/env python3
"""Render frames of a demo-score ALOHA-insertion episode with MuJoCo's own
Python renderer (mujoco 3.3.7, EGL) and compare them with the images
demo-score stored, pixel by pixel.

  render_parity.py EPISODE.hdf5 CAMERA T [T ...]
    -> JSON: per frame the largest and mean absolute difference, and the
       mean difference against the vertically flipped image (which must be
       large, or the check could not tell an upside-down image).

The scene is posed from the episode's own observations as demo-score's
renderer poses it: joints from observations/qpos (grippers normalised 0..1),
the second finger mirrored, peg and socket from observations/environment_state.
"""
import json
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")
import h5py  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

CLOSE, OPEN = 0.01844, 0.05800  # gym-aloha's puppet gripper finger positions (m)
ASSETS = os.environ.get(
    "DEMO_SCORE_ALOHA_ASSETS",
    os.path.join(os.path.dirname(__file__), "..", ".deps", "mujoco-py", "gym_aloha", "assets"),
)


def main(path, camera, frames):
    model = mujoco.MjModel.from_xml_path(os.path.join(ASSETS, "bimanual_viperx_insertion.xml"))
    data = mujoco.MjData(model)
    out = []
    with h5py.File(path, "r") as f:
        ours = f[f"observations/images/{camera}"]
        h, w = ours.shape[1:3]
        renderer = mujoco.Renderer(model, h, w)
        for t in frames:
            state = f["observations/qpos"][t].astype(np.float64)
            data.qpos[16:30] = f["observations/environment_state"][t]
            for side, q in [(0, 0), (7, 8)]:
                data.qpos[q:q + 6] = state[side:side + 6]
                finger = CLOSE + state[side + 6] * (OPEN - CLOSE)
                data.qpos[q + 6], data.qpos[q + 7] = finger, -finger
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=camera)
            ref = renderer.render().astype(int)
            img = ours[t].astype(int)
            out.append({
                "frame": t,
                "max_abs_diff": int(np.abs(ref - img).max()),
                "mean_abs_diff": float(np.abs(ref - img).mean()),
                "flipped_mean_abs_diff": float(np.abs(ref[::-1] - img).mean()),
            })
        renderer.close()
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], [int(t) for t in sys.argv[3:]])
