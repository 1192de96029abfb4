"""Parity of demo-score's ALOHA insertion env with gym-aloha (same MuJoCo wheel).

Replays an action sequence through gym-aloha's own task code — its action
mapping (`BimanualViperXTask.before_step`), reset (`InsertionTask` with
`sample_insertion_pose`) and reward (`InsertionTask.get_reward`) — on plain
`mujoco` with dm_control's legacy step (10 × mj_step, then mj_step1), which is
bit-identical to the dm_control env with rendering off. dm_control and
gymnasium are stubbed: only their base classes are touched.

Usage: python aloha_parity.py ACTIONS.json SEED OUT.json
  ACTIONS.json: [[14 floats], ...]; OUT.json: {"qpos": [[30 floats], ...], "reward": [...]}
"""
import importlib
import json
import os
import sys
import types

import mujoco
import numpy as np


def stub_modules():
    suite = types.ModuleType("dm_control.suite")
    base = types.ModuleType("dm_control.suite.base")

    class Task:
        def __init__(self, random=None):
            pass

        def before_step(self, action, physics):
            physics.data.ctrl[:] = action

        def initialize_episode(self, physics):
            pass

    base.Task = Task
    suite.base = base
    sys.modules.update({"dm_control": types.ModuleType("dm_control"), "dm_control.suite": suite, "dm_control.suite.base": base})
    reg = types.ModuleType("gymnasium.envs.registration")
    reg.register = lambda **kw: None
    envs = types.ModuleType("gymnasium.envs")
    envs.registration = reg
    gym = types.ModuleType("gymnasium")
    gym.envs = envs
    sys.modules.update({"gymnasium": gym, "gymnasium.envs": envs, "gymnasium.envs.registration": reg})


class Physics:
    """The slice of dm_control's Physics that gym-aloha's task code reads."""

    def __init__(self, model, data):
        self.model = types.SimpleNamespace(id2name=lambda i, kind: mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i))
        self.data = data


class Scene:
    """gym-aloha's insertion scene and task code on plain mujoco (dm_control and gymnasium stubbed)."""

    def __init__(self):
        stub_modules()
        self.sim = importlib.import_module("gym_aloha.tasks.sim")
        self.utils = importlib.import_module("gym_aloha.utils")
        self.constants = importlib.import_module("gym_aloha.constants")
        assets = os.path.join(os.path.dirname(self.sim.__file__), "..", "assets")
        self.model = mujoco.MjModel.from_xml_path(f"{assets}/bimanual_viperx_insertion.xml")
        self.data = mujoco.MjData(self.model)
        self.physics = Physics(self.model, self.data)
        self.task = self.sim.InsertionTask()

    def reset(self, seed):
        """InsertionTask.initialize_episode (reset_context = resetData … forward)."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:16] = self.constants.START_ARM_POSE
        self.data.ctrl[:] = self.constants.START_ARM_POSE
        self.data.qpos[-14:] = np.concatenate(self.utils.sample_insertion_pose(seed))  # (peg, socket)
        mujoco.mj_forward(self.model, self.data)

    def step(self, action):
        """One control step as dm_control's legacy step takes it: 10 physics steps, then mj_step1."""
        self.task.before_step(action, self.physics)
        for _ in range(10):
            mujoco.mj_step(self.model, self.data)
        mujoco.mj_step1(self.model, self.data)


def main():
    actions_path, seed, out_path = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    scene = Scene()
    scene.reset(seed)
    qpos, reward = [], []
    for a in json.load(open(actions_path)):
        scene.step(np.asarray(a, dtype=np.float64))
        qpos.append(scene.data.qpos.tolist())
        reward.append(scene.task.get_reward(scene.physics))
    json.dump({"qpos": qpos, "reward": reward, "mujoco": mujoco.__version__}, open(out_path, "w"))


if __name__ == "__main__":
    main()
