"""Does robomimic 0.3.0's own trainer train on an HDF5 file demo-score wrote?

  .venv-lerobot/bin/python tools/robomimic_train_check.py FILE [ALGO] [FILTER_KEY]

Runs `robomimic.scripts.train.train` with robomimic's default config of ALGO (bc or iql;
default bc) for one short epoch (5 gradient steps, batch 16) on the CPU, on FILE's low-dim
observations, restricted to FILTER_KEY (e.g. `demo_score` in curate's `masked/demos.hdf5`)
when given; no rollouts (robomimic would need the simulator), no saving, no TensorBoard.
Prints the last logged training loss; exits 1 when robomimic fails.
"""

import sys
import tempfile


def main() -> int:
    import h5py
    import robomimic.scripts.train as train_script
    from robomimic.config import config_factory

    path = sys.argv[1]
    algo = sys.argv[2] if len(sys.argv) > 2 else "bc"
    filter_key = sys.argv[3] if len(sys.argv) > 3 else None
    with h5py.File(path, "r") as f:
        first = sorted(f["data"].keys())[0]
        obs_keys = sorted(f[f"data/{first}/obs"].keys())
    config = config_factory(algo)
    with config.unlocked(), tempfile.TemporaryDirectory() as out:
        config.train.data = path
        config.train.output_dir = out
        config.train.hdf5_filter_key = filter_key
        config.train.num_epochs = 1
        config.train.batch_size = 16
        config.train.num_data_workers = 0
        config.train.hdf5_cache_mode = "low_dim"
        config.experiment.name = "demo-score-check"
        config.experiment.epoch_every_n_steps = 5
        config.experiment.validate = False
        config.experiment.rollout.enabled = False
        config.experiment.save.enabled = False
        config.experiment.logging.log_tb = False
        config.experiment.logging.log_wandb = False
        config.observation.modalities.obs.low_dim = obs_keys
        config.observation.modalities.obs.rgb = []
        try:
            train_script.train(config, device="cpu")
        except Exception as e:  # noqa: BLE001 - name the file robomimic refused
            print(f"{path}: robomimic 0.3.0's {algo} training failed: {type(e).__name__}: {e}", file=sys.stderr)
            return 1
    print(f"robomimic 0.3.0 trained {algo} for 5 steps on {path}" + (f" (filter key {filter_key})" if filter_key else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
