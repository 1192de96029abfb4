"""A 2-D point reaching a goal: the bridge's test environment.

Observation: a dict with the point's position and the goal (both 2-D).
Action: a 2-D velocity, clipped to [-1, 1], times 0.1 per step. Success:
within 0.1 of the goal (`info["is_success"]`). `fail_at_step` raises inside
`step` (to test how an environment's exception is reported); `exit_at_step`
ends the whole worker process there (a killed worker). `count_live` adds a
`live` entry: how many Reach envs this process still holds, each kept in a
reference cycle as robosuite's are (to test that a closed env is freed).
"""

import weakref

import gymnasium as gym
import numpy as np

LIVE = weakref.WeakSet()


class Reach(gym.Env):
    metadata = {"render_fps": 10}

    def __init__(self, max_steps=40, fail_at_step=None, exit_at_step=None, count_live=False):
        spaces = {
            "pos": gym.spaces.Box(-2.0, 2.0, (2,), np.float32),
            "goal": gym.spaces.Box(-2.0, 2.0, (2,), np.float32),
        }
        if count_live:
            spaces["live"] = gym.spaces.Box(0.0, np.inf, (1,), np.float32)
            self.cycle = self
            LIVE.add(self)
        self.count_live = count_live
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.max_steps = max_steps
        self.fail_at_step = fail_at_step
        self.exit_at_step = exit_at_step

    def _obs(self):
        obs = {"pos": self.pos.copy(), "goal": self.goal.copy()}
        if self.count_live:
            obs["live"] = np.array([len(LIVE)], np.float32)
        return obs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        self.goal = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        if self.exit_at_step is not None and self.t >= self.exit_at_step:
            import os

            os._exit(3)
        if self.fail_at_step is not None and self.t >= self.fail_at_step:
            raise RuntimeError(f"Reach failed on purpose at step {self.t}")
        self.pos = (self.pos + 0.1 * np.clip(action, -1, 1)).astype(np.float32)
        dist = float(np.linalg.norm(self.pos - self.goal))
        success = dist < 0.1
        return self._obs(), -dist, success, self.t >= self.max_steps, {"is_success": success}


def make(**kwargs):
    return Reach(**kwargs)
