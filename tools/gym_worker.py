"""demo-score's gymnasium bridge, worker side.

`demo-score` starts one of these per worker thread and drives the
environments it hosts over stdin/stdout: length-prefixed little-endian
frames, the first byte of each a tag. demo-score's policies act in Rust; this
process only resets and steps the user's Python environment.

  → b"M" + JSON {"env": "gym:ID" | "python:MODULE:FACTORY", "config": {...}}
  ← b"K" + JSON {"env_id", "observation": [[key, dims], ...], "action_dims", "max_steps", "fps"}
  → b"R" + u32 env_id + u64 seed             ← b"O" + f32 observation (features concatenated)
  → b"S" + u32 env_id + f32 action           ← b"T" + f32 reward + u8 done + u8 success + f32 observation
  → b"D" + u32 env_id (close it)            ← b"D"
  → b"X" (exit)
  ← b"E" + UTF-8 traceback, for any request that raised

Config (all optional): "observation": {"env key": "feature key", ...} picks and
names the observation's entries (default: an array is `observation.state`, a
dict's entry `k` is `observation.k`); "success_key": the info entry that says
success (default: "is_success", then "success"); "success_reward": count a
reward at least this high as success instead; "max_steps"; "fps"; "kwargs"
for the env's constructor. A task name may end in "?label": the same env
under another name, with its own config.
"""

import gc
import importlib
import json
import struct
import sys
import traceback

import numpy as np

# The project's own example environments (tools/gym_envs) import as `gym_envs`.
sys.path.insert(0, __file__.rsplit("/", 1)[0])


def read_frame(stream):
    head = stream.read(4)
    if len(head) < 4:
        return None
    (n,) = struct.unpack("<I", head)
    return stream.read(n)


def write_frame(stream, payload):
    # One write per frame: one system call per reply.
    stream.write(struct.pack("<I", len(payload)) + payload)
    stream.flush()


def make(name, config):
    kwargs = config.get("kwargs", {})
    # A "?label" suffix names a variant of the same env with its own config.
    name = name.split("?", 1)[0]
    if name.startswith("gym:"):
        import gymnasium

        env_id = name[len("gym:"):]
        module = env_id.split("/", 1)[0] if "/" in env_id else None
        if module:
            # Registering environments is a side effect of importing their package.
            importlib.import_module(module)
        return gymnasium.make(env_id, **kwargs)
    if name.startswith("python:"):
        parts = name.split(":")
        if len(parts) != 3:
            raise ValueError(f"expected python:MODULE:FACTORY, got {name!r}")
        factory = getattr(importlib.import_module(parts[1]), parts[2])
        return factory(**kwargs)
    raise ValueError(f"expected gym:ID or python:MODULE:FACTORY, got {name!r}")


class Hosted:
    """One environment and how its observations and success are read."""

    def __init__(self, env, config):
        self.env = env
        self.config = config
        space = env.observation_space
        mapping = config.get("observation")
        if hasattr(space, "spaces"):
            keys = list(space.spaces.keys())
            if mapping is None:
                mapping = {k: f"observation.{k}" for k in keys}
            self.entries = [(k, mapping[k], int(np.prod(space.spaces[k].shape))) for k in keys if k in mapping]
        else:
            key = (mapping or {}).get("state", "observation.state")
            self.entries = [(None, key, int(np.prod(space.shape)))]
        self.action_dims = int(np.prod(env.action_space.shape))
        spec_steps = getattr(getattr(env, "spec", None), "max_episode_steps", None)
        self.max_steps = int(config.get("max_steps") or spec_steps or 1000)
        self.fps = float(config.get("fps") or env.metadata.get("render_fps") or 50)

    def spec(self, env_id):
        return {
            "env_id": env_id,
            "observation": [[key, dims] for _, key, dims in self.entries],
            "action_dims": self.action_dims,
            "max_steps": self.max_steps,
            "fps": self.fps,
        }

    def flat(self, obs):
        parts = []
        for k, _, dims in self.entries:
            v = obs if k is None else obs[k]
            parts.append(np.asarray(v, dtype=np.float32).reshape(-1)[:dims])
        return np.concatenate(parts).astype("<f4").tobytes()

    def success(self, reward, info):
        if "success_reward" in self.config:
            return reward >= float(self.config["success_reward"])
        key = self.config.get("success_key")
        for k in [key] if key else ["is_success", "success"]:
            if k in info:
                return bool(np.asarray(info[k]).any())
        return False


def main():
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    # Anything the environment prints must not corrupt the protocol.
    sys.stdout = sys.stderr
    envs = []
    while True:
        frame = read_frame(stdin)
        if frame is None or frame[:1] == b"X":
            return
        tag, body = frame[:1], frame[1:]
        try:
            if tag == b"M":
                req = json.loads(body)
                # No local name for it: `D` must leave the list the only holder.
                envs.append(Hosted(make(req["env"], req.get("config") or {}), req.get("config") or {}))
                write_frame(stdout, b"K" + json.dumps(envs[-1].spec(len(envs) - 1)).encode())
            elif tag == b"R":
                env_id, seed = struct.unpack("<IQ", body[:12])
                obs, _ = envs[env_id].env.reset(seed=seed)
                write_frame(stdout, b"O" + envs[env_id].flat(obs))
            elif tag == b"S":
                (env_id,) = struct.unpack("<I", body[:4])
                h = envs[env_id]
                action = np.frombuffer(body[4:], dtype="<f4").reshape(h.env.action_space.shape)
                obs, reward, terminated, truncated, info = h.env.step(action)
                reward = float(reward)
                head = struct.pack("<fBB", reward, bool(terminated or truncated), h.success(reward, info))
                write_frame(stdout, b"T" + head + h.flat(obs))
            elif tag == b"D":
                (env_id,) = struct.unpack("<I", body[:4])
                if envs[env_id] is not None:
                    envs[env_id].env.close()
                envs[env_id] = None
                # Environments hold reference cycles (robosuite's env, robots and
                # controllers), which only the cycle collector frees, and it does
                # not see the native memory behind them: without this each closed
                # Square env left 120 MB behind, and a long run's worker was
                # killed for memory.
                gc.collect()
                write_frame(stdout, b"D")
            else:
                raise ValueError(f"unknown request {tag!r}")
        except Exception:
            write_frame(stdout, b"E" + traceback.format_exc().encode())


def bench(name, steps, config):
    """The environment's own loop in Python (zero actions, reset when done):
    the reference `demo-score perf sim --env` measures the bridge against."""
    import time

    h = Hosted(make(name, config), config)
    zero = np.zeros(h.env.action_space.shape, dtype=h.env.action_space.dtype)
    h.env.reset(seed=0)
    t = time.perf_counter()
    for i in range(steps):
        obs, reward, terminated, truncated, info = h.env.step(zero)
        h.flat(obs)
        if terminated or truncated:
            h.env.reset(seed=i + 1)
    seconds = time.perf_counter() - t
    print(json.dumps({"steps": steps, "seconds": seconds}))


if __name__ == "__main__":
    if len(sys.argv) >= 4 and sys.argv[1] == "--bench":
        bench(sys.argv[2], int(sys.argv[3]), (json.loads(sys.argv[4]) if len(sys.argv) > 4 else None) or {})
    else:
        main()
