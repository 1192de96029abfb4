"""robomimic's Square (robosuite 1.5.2 `NutAssemblySquare`) as a gymnasium env, for the bridge.

`python:gym_envs.square:make` is robosuite's own environment: a Panda with
robosuite's default controller for it (the arm's OSC_POSE: 7-d actions in
[-1, 1], position and axis-angle deltas plus the gripper), no cameras, the
square nut placed by robosuite's own sampler, 20 Hz control and a 400-step
horizon (robomimic's for Square PH). `reset(seed=...)` reseeds robosuite's
generator, so a seed decides the nut's pose and the arm's initial noise.

Observation (a dict, so the bridge names them `observation.<key>`): `object`
(robosuite 1.5's 14-d `object-state`: the nut's pose relative to the gripper,
then its world pose; robosuite 1.4 had them the other way round), `eef_pos` (3), `eef_quat` (4, xyzw) and `gripper_qpos` (2): the 23
low-dimensional inputs robomimic and Diffusion Policy train on. Success:
robosuite's `_check_success()` (the nut on the square peg, the gripper away),
reported as `info["is_success"]`; the episode ends there.

Needs robosuite 1.5.2 on MuJoCo 3.3.7 (`make square-setup` installs them into
.venv-square; run with DEMO_SCORE_PYTHON=.venv-square/bin/python).
"""

import os

import numpy as np

KEYS = {
    "object": "object-state",
    "eef_pos": "robot0_eef_pos",
    "eef_quat": "robot0_eef_quat",
    "gripper_qpos": "robot0_gripper_qpos",
}


def make(horizon=400, control_freq=20):
    os.environ.setdefault("MUJOCO_GL", "disable")
    import logging

    import gymnasium as gym
    import robosuite

    # robosuite logs its controller config at INFO and WARNING every time an
    # env is made (one per worker): keep a run's log for its errors.
    logging.getLogger("robosuite_logs").setLevel(logging.ERROR)
    from robosuite.controllers import load_composite_controller_config

    class Square(gym.Env):
        metadata = {"render_fps": control_freq}

        def __init__(self):
            self.env = robosuite.make(
                "NutAssemblySquare",
                robots="Panda",
                controller_configs=load_composite_controller_config(controller="BASIC", robot="Panda"),
                has_renderer=False,
                has_offscreen_renderer=False,
                use_camera_obs=False,
                use_object_obs=True,
                reward_shaping=False,
                control_freq=control_freq,
                horizon=horizon,
                ignore_done=True,
                hard_reset=False,
            )
            low, high = self.env.action_spec
            self.action_space = gym.spaces.Box(low.astype(np.float32), high.astype(np.float32))
            obs = self.env.reset()
            self.observation_space = gym.spaces.Dict(
                {k: gym.spaces.Box(-np.inf, np.inf, obs[v].shape, np.float64) for k, v in KEYS.items()}
            )

        def _obs(self, obs):
            return {k: np.asarray(obs[v], dtype=np.float64) for k, v in KEYS.items()}

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            if seed is not None:
                # One generator for the nut sampler and the robot's initial
                # noise (robosuite 1.5 draws both from env.rng); the sampler
                # keeps its own reference across soft resets.
                rng = np.random.default_rng(seed)
                self.env.rng = rng
                for s in self.env.placement_initializer.samplers.values():
                    s.rng = rng
            self.env.reset()
            # reset()'s own observation carries the nut-to-gripper pose as
            # zeros (its sensors are read before the nut settles in the
            # cache); read them again.
            return self._obs(self.env._get_observations(force_update=True)), {}

        def step(self, action):
            obs, reward, _, info = self.env.step(np.asarray(action, dtype=np.float64))
            success = bool(self.env._check_success())
            info = {"is_success": success}
            return self._obs(obs), float(reward), success, False, info

    return gym.wrappers.TimeLimit(Square(), max_episode_steps=horizon)
