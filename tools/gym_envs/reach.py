"""A 2-D point reaching a goal: the bridge's test environment.

Observation: a dict with the point's position and the goal (both 2-D).
Action: a 2-D velocity, clipped to [-1, 1], times 0.1 per step. Success:
within 0.1 of the goal (`info["is_success"]`). `fail_at_step` raises inside
`step` (to test how an environment's exception is reported); `exit_at_step`
ends the whole worker process there (a killed worker). `count_live` adds a
`live` entry: how many Reach envs this process still holds, each kept in a
reference cycle as robosuite's are (to test that a closed env is freed).
`fault` ("segfault", "hang" or "leak") makes the worker crash, hang or grow by
`leak_mb` at `fault_at_step`, for the seeds in `fault_seeds` (all if None);
with `fault_once_dir`, only on the first try of each seed (a marker file
there says it happened), so that a retry on a fresh worker plays through.
"""

import weakref

import gymnasium as gym
import numpy as np

LIVE = weakref.WeakSet()
LEAKED = []


class Reach(gym.Env):
    metadata = {"render_fps": 10}

    def __init__(self, max_steps=40, fail_at_step=None, exit_at_step=None, count_live=False,
                 fault=None, fault_at_step=2, fault_seeds=None, fault_once_dir=None, leak_mb=400):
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
        self.fault, self.fault_at_step, self.fault_seeds = fault, fault_at_step, fault_seeds
        self.fault_once_dir, self.leak_mb = fault_once_dir, leak_mb
        self.seed_now = None

    def _obs(self):
        obs = {"pos": self.pos.copy(), "goal": self.goal.copy()}
        if self.count_live:
            obs["live"] = np.array([len(LIVE)], np.float32)
        return obs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.seed_now = seed
        self.pos = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        self.goal = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        self.t = 0
        return self._obs(), {}

    def _fault(self):
        if self.fault is None or self.t != self.fault_at_step:
            return
        if self.fault_seeds is not None and self.seed_now not in self.fault_seeds:
            return
        if self.fault_once_dir is not None:
            import os

            marker = os.path.join(self.fault_once_dir, f"seed{self.seed_now}")
            if os.path.exists(marker):
                return
            open(marker, "w").close()
        if self.fault == "segfault":
            import ctypes

            ctypes.string_at(0)
        elif self.fault == "hang":
            import time

            while True:
                time.sleep(1)
        elif self.fault == "leak":
            LEAKED.append(np.ones(self.leak_mb * 1024 * 256, np.float32))

    def step(self, action):
        self.t += 1
        self._fault()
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
