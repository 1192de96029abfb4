"""gym-aloha's insertion with its cameras off, for the bridge.

Both factories build gym-aloha 0.1.5's own `gym_aloha/AlohaInsertion-v0`
(dm_control on MuJoCo) with rendering replaced by zeros: three 640x480
software-GL cameras per step would be the whole cost. gym-aloha 0.1.5 has no
state-only observation type of its own, so:

- `python:gym_envs.aloha:insertion` observes only the 14 joint positions
  (`agent_pos`), as a LeRobot policy without images would (the bridge's
  overhead benchmark);
- `python:gym_envs.aloha:insertion_state` observes what the built-in
  `aloha-insertion` task does, read from the same physics through gym-aloha's
  own task code: `state` (14 joint positions, grippers normalised),
  `velocity` (their velocities) and `environment_state` (peg and socket poses,
  xyz + wxyz each), which the bridge names `observation.state`,
  `observation.velocity` and `observation.environment_state`. A policy
  trained on the built-in task acts in it unchanged, and a replayed scripted
  demo can be compared step by step (crates/sim/tests/gym_aloha.rs).

Needs gym-aloha, dm-control and MuJoCo 3.3.7 (`make setup` installs them into
.venv).
"""

import os

import numpy as np


def _make(max_episode_steps):
    # No OpenGL context at all (dm_control would otherwise probe GLFW and warn
    # that there is no display); rendering is replaced below.
    os.environ.setdefault("MUJOCO_GL", "disable")
    import dm_control.mujoco

    dm_control.mujoco.Physics.render = lambda self, *a, **k: np.zeros((8, 8, 3), dtype=np.uint8)
    import gymnasium as gym
    import gym_aloha  # noqa: F401  (registers the env)

    return gym.make(
        "gym_aloha/AlohaInsertion-v0",
        obs_type="pixels_agent_pos",
        observation_width=8,
        observation_height=8,
        max_episode_steps=max_episode_steps,
    )


def insertion(max_episode_steps=400):
    import gymnasium as gym

    return gym.wrappers.FilterObservation(_make(max_episode_steps), ["agent_pos"])


def insertion_state(max_episode_steps=400):
    import gymnasium as gym

    class StateObservation(gym.ObservationWrapper):
        """gym-aloha's observation replaced by its task's state readings."""

        def __init__(self, env):
            super().__init__(env)
            box = lambda n: gym.spaces.Box(-np.inf, np.inf, (n,), np.float64)  # noqa: E731
            self.observation_space = gym.spaces.Dict(
                {"state": box(14), "velocity": box(14), "environment_state": box(14)}
            )

        def observation(self, _observation):
            dm_env = self.env.unwrapped._env
            task, physics = dm_env.task, dm_env.physics
            return {
                "state": task.get_qpos(physics),
                "velocity": task.get_qvel(physics),
                "environment_state": task.get_env_state(physics),
            }

    return StateObservation(_make(max_episode_steps))
