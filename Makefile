# The two commands a newcomer needs:  `make demo`  and  `make test`.
# Both first install the project-local tools into .venv (the demo: LibTorch and
# MuJoCo; the tests also CMake, pyarrow, h5py, ...); cargo finds them through
# .cargo/config.toml.

PYTHON ?= python3
VENV   := .venv
STAMP  := $(VENV)/.installed
BUILD_STAMP := $(VENV)/.installed-build

.PHONY: setup setup-build demo test python test-python bench-io bench-setup bench-curate bench-aloha bench-policy cuda cpu fixtures lint square-setup lerobot-setup lerobot-fixtures

setup: $(STAMP)

setup-build: $(BUILD_STAMP)

# What a build links and the demo runs: LibTorch (tch) and MuJoCo, nothing else.
$(BUILD_STAMP): tools/requirements-libtorch.txt tools/requirements-mujoco.txt
	$(PYTHON) -m venv $(VENV)
	# LibTorch for tch: the torch wheel's CPU libraries plus the two CUDA runtime
	# stubs libtorch_cpu.so links against (not the 3 GB CUDA stack; see the file).
	$(VENV)/bin/python -m pip install --quiet --no-deps -r tools/requirements-libtorch.txt
	mkdir -p .deps
	ln -sfn "$$($(VENV)/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')/torch" .deps/libtorch
	# MuJoCo's C library (the wheel has no unversioned libmujoco.so, so link one)
	# and gym-aloha's scene files, outside the venv: nothing imports them.
	$(VENV)/bin/python -m pip install --quiet --no-deps --upgrade --target .deps/mujoco-py -r tools/requirements-mujoco.txt
	mkdir -p .deps/mujoco/lib
	ln -sfn ../../mujoco-py/mujoco/libmujoco.so.3.3.7 .deps/mujoco/lib/libmujoco.so
	ln -sfn ../../mujoco-py/mujoco/libmujoco.so.3.3.7 .deps/mujoco/lib/libmujoco.so.3.3.7
	touch $@

# Everything the tests need besides: CMake (HDF5's build), pyarrow and h5py
# (the formats' reference readers), the Python package's test tools, Ray.
$(STAMP): $(BUILD_STAMP) tools/requirements.txt python/requirements-test.txt
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -r tools/requirements.txt -r python/requirements-test.txt
	touch $@

# The dev profile (dependencies optimized, see Cargo.toml), without the
# `hdf5` feature: HDF5's C library, built by CMake, is about a quarter of a
# fresh build and the demo reads and writes LeRobot only (docs/benchmarks.md,
# "A newcomer's first build"). `make test` builds everything.
demo: setup-build
	cargo build -p demo-score --no-default-features
	target/debug/demo-score demo

test: setup
	cargo test --workspace
	$(MAKE) test-python

# The Python package (python/), built in place into .venv with the dev profile
# (it reuses what `cargo test` compiled). Users install it with `pip install ./python`.
python: setup
	VIRTUAL_ENV=$(abspath $(VENV)) $(VENV)/bin/maturin develop --quiet --manifest-path python/Cargo.toml

# pytest of the Python package; DEMO_SCORE_BIN lets it compare against the CLI.
# `--workspace --bins`: the binary `cargo test --workspace` built, with the
# same features (`-p demo-score` alone resolves others and recompiles half the tree).
test-python: python
	cargo build --quiet --workspace --bins
	DEMO_SCORE_BIN=$(abspath target/debug/demo-score) $(VENV)/bin/python -m pytest -q python/tests

bench-io: setup
	cargo run --release -p demo-score -- perf io

# Regenerate the committed test fixtures with the formats' reference writers.
fixtures: setup
	$(VENV)/bin/python tools/make_fixtures.py crates/data/tests/fixtures

lint: setup
	cargo fmt --all -- --check
	cargo clippy --workspace --all-targets -- -D warnings

# robosuite 1.5.2 for the Square task (tools/gym_envs/square.py), in its own venv;
# run with DEMO_SCORE_PYTHON=.venv-square/bin/python.
square-setup: .venv-square/.installed

.venv-square/.installed: tools/requirements-square.txt
	$(PYTHON) -m venv .venv-square
	.venv-square/bin/python -m pip install --quiet --upgrade pip
	.venv-square/bin/python -m pip install --quiet -r tools/requirements-square.txt
	touch $@

# LeRobot 0.4.4 and robomimic 0.3.0 themselves, in their own venv, for the
# trainer checks: with it, `cargo test` opens every LeRobot dataset and
# robomimic file we write with those libraries' own loaders
# (crates/cli/tests/trainers.rs; skipped without it). CI installs it.
lerobot-setup: .venv-lerobot/.installed

.venv-lerobot/.installed: tools/requirements-lerobot.txt tools/requirements-robomimic.txt
	$(PYTHON) -m venv .venv-lerobot
	.venv-lerobot/bin/python -m pip install --quiet --upgrade pip
	.venv-lerobot/bin/python -m pip install --quiet -r tools/requirements-lerobot.txt
	.venv-lerobot/bin/python -m pip install --quiet --no-deps -r tools/requirements-robomimic.txt
	touch $@

# Regenerate the fixture LeRobot's own writer records (rollouts with next.success).
lerobot-fixtures: lerobot-setup
	HF_LEROBOT_HOME=$$(mktemp -d) .venv-lerobot/bin/python tools/make_lerobot_recorded.py crates/data/tests/fixtures/lerobot_recorded

# Full PyTorch (4.7 GB, with CUDA libraries) for the benchmarks' Python references only.
bench-setup: setup
	test -x .venv-ref/bin/python || $(PYTHON) -m venv .venv-ref
	.venv-ref/bin/python -m pip install --quiet torch==2.13.0 numpy==2.4.6
	# gym-aloha's env for the simulator benchmark (its own pin would pull MuJoCo 3.8).
	.venv-ref/bin/python -m pip install --quiet mujoco==3.3.7 dm-control==1.0.34 gymnasium==1.4.0 imageio==2.37.0
	.venv-ref/bin/python -m pip install --quiet --no-deps gym-aloha==0.1.5

bench-curate: bench-setup
	cargo run --release -p demo-score -- perf curate

bench-aloha: bench-setup
	cargo run --release -p demo-score -- perf sim --task aloha-insertion --episodes 50 --noise 0,0.01

bench-policy: bench-setup
	cargo run --release -p demo-score -- perf policy

# Build against the full CUDA torch wheel (in .venv-ref) instead of the lean CPU
# libraries; `make cpu` switches back. Each relinks torch-sys and what uses it.
cuda: bench-setup
	ln -sfn "$$(.venv-ref/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')/torch" .deps/libtorch
	cargo clean -p torch-sys

cpu: setup
	ln -sfn "$$($(VENV)/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')/torch" .deps/libtorch
	cargo clean -p torch-sys
