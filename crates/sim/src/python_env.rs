//! The user's own Python simulator as an [`Env`]: `gym:ID` (a gymnasium
//! registration, e.g. `gym:gym_aloha/AlohaInsertion-v0`) or
//! `python:MODULE:FACTORY` (a function returning a gymnasium-style env).
//!
//! demo-score's policies act in Rust; the environments live in Python worker
//! processes (`tools/gym_worker.py`), one per worker thread, each hosting the
//! environments its thread steps. They talk over the worker's stdin/stdout
//! in length-prefixed binary frames (the protocol is in the worker's
//! docstring): a step costs one small write and one small read, no JSON and
//! no pickling.
//!
//! An exception in the environment, or a worker that dies, fails only the
//! episodes on that worker: [`Env::failure`] carries the Python traceback, and
//! the runner names the environment, the episode and its seed.

use crate::SimError;
use std::collections::{HashMap, HashSet};
use std::io::{BufReader, Read, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::{Arc, Mutex, OnceLock};

use crate::{Env, EnvSpec, Observation, Step};

/// Whether `task` names a Python environment rather than a built-in task.
pub fn is_python_task(task: &str) -> bool {
    task.starts_with("gym:") || task.starts_with("python:")
}

/// The interpreter the workers run: `$DEMO_SCORE_PYTHON`, else the project
/// venv's (`make setup`), else `python3`.
pub fn interpreter() -> PathBuf {
    if let Some(p) = std::env::var_os("DEMO_SCORE_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
    if venv.exists() {
        return venv;
    }
    PathBuf::from("python3")
}

/// The worker script: `$DEMO_SCORE_GYM_WORKER`, else the repository's.
pub fn worker_script() -> PathBuf {
    if let Some(p) = std::env::var_os("DEMO_SCORE_GYM_WORKER") {
        return PathBuf::from(p);
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tools/gym_worker.py")
}

/// Feature keys and task names live for the whole process (the spec's
/// fields are `&'static str`); each distinct one is stored once.
fn intern(s: &str) -> &'static str {
    static NAMES: OnceLock<Mutex<HashSet<&'static str>>> = OnceLock::new();
    let mut names = NAMES
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    if let Some(&n) = names.get(s) {
        return n;
    }
    let leaked: &'static str = Box::leak(s.to_string().into_boxed_str());
    names.insert(leaked);
    leaked
}

/// One worker process and its pipes.
struct Worker {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    /// A request failed at the pipe: the process is gone or going.
    dead: bool,
    /// The core it is pinned to (its driving thread is pinned there while it
    /// holds environments).
    core: Option<usize>,
    /// Its `/proc/PID/statm`, kept open: one `pread` per request reads its
    /// resident memory (about a microsecond).
    statm: Option<std::fs::File>,
}

/// What a worker may take: the deadline of one request and its memory cap
/// (from the env's [`EnvConfig`]).
#[derive(Debug, Clone, Copy)]
struct Limits {
    deadline: std::time::Duration,
    memory_cap_kb: u64,
}

impl Limits {
    fn of(config: &EnvConfig) -> Limits {
        Limits {
            deadline: std::time::Duration::from_secs_f64(
                config.step_timeout_s.unwrap_or(STEP_TIMEOUT_S),
            ),
            memory_cap_kb: (config.memory_cap_mb.unwrap_or(MEMORY_CAP_MB) * 1024.0) as u64,
        }
    }
}

/// Resident memory in kB from an open `/proc/PID/statm`, if readable.
fn resident_kb(statm: &std::fs::File) -> Option<u64> {
    use std::os::unix::fs::FileExt;
    let mut buf = [0u8; 128];
    let n = statm.read_at(&mut buf, 0).ok()?;
    let text = std::str::from_utf8(&buf[..n]).ok()?;
    let pages: u64 = text.split_whitespace().nth(1)?.parse().ok()?;
    // SAFETY: sysconf has no preconditions.
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    Some(pages * page.max(1) as u64 / 1024)
}

/// Wait until `fd` has data to read, at most `deadline`; false on timeout.
fn readable_within(fd: std::os::fd::RawFd, deadline: std::time::Duration) -> bool {
    let until = std::time::Instant::now() + deadline;
    loop {
        let left = until.saturating_duration_since(std::time::Instant::now());
        let mut p = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        let ms = left.as_millis().min(i32::MAX as u128) as i32;
        // SAFETY: one valid pollfd for the duration of the call.
        let n = unsafe { libc::poll(&mut p, 1, ms) };
        if n > 0 {
            // Data, or the other end closed (read_exact then reports it).
            return true;
        }
        if n == 0 || left.is_zero() {
            return false;
        }
        // EINTR: poll again for what is left.
    }
}

/// Pinning a worker and its driving thread to one core. Measured with
/// `perf sim --env` on gym-aloha's insertion (2 cores): 22–29% added to the
/// env's own step time with the two free to run on either core (each request
/// wakes the other process on the other core), 3.6% on one core.
#[cfg(target_os = "linux")]
mod affinity {
    use std::cell::RefCell;

    fn get() -> Option<libc::cpu_set_t> {
        // SAFETY: cpu_set_t is plain data; the kernel fills at most its size.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            (libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) == 0)
                .then_some(set)
        }
    }

    fn set(pid: libc::pid_t, mask: &libc::cpu_set_t) {
        // SAFETY: a valid set of the right size; failure only leaves affinity as it was.
        unsafe {
            libc::sched_setaffinity(pid, std::mem::size_of::<libc::cpu_set_t>(), mask);
        }
    }

    fn one(core: usize) -> libc::cpu_set_t {
        // SAFETY: CPU_ZERO/CPU_SET write within the set.
        unsafe {
            let mut s: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_ZERO(&mut s);
            libc::CPU_SET(core, &mut s);
            s
        }
    }

    /// The core a new worker of this thread goes to: the worker threads
    /// (rayon's) take the allowed cores in turn; other threads are not pinned.
    pub fn core_for_this_thread() -> Option<usize> {
        let index = rayon::current_thread_index()?;
        let allowed = get()?;
        // SAFETY: CPU_ISSET reads within the set.
        let cores: Vec<usize> = (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| unsafe { libc::CPU_ISSET(c, &allowed) })
            .collect();
        (!cores.is_empty()).then(|| cores[index % cores.len()])
    }

    /// Pin the worker process `pid` to `core`.
    pub fn pin_process(pid: u32, core: usize) {
        set(pid as libc::pid_t, &one(core));
    }

    thread_local! {
        /// (environments holding this thread pinned, the mask to restore).
        static HELD: RefCell<(usize, Option<libc::cpu_set_t>)> = const { RefCell::new((0, None)) };
    }

    /// Pin this thread to `core` until as many [`release`]s.
    pub fn hold(core: usize) {
        HELD.with(|h| {
            let mut h = h.borrow_mut();
            if h.0 == 0 {
                h.1 = get();
                set(0, &one(core));
            }
            h.0 += 1;
        });
    }

    /// Undo one [`hold`]; the last restores the thread's own mask.
    pub fn release() {
        HELD.with(|h| {
            let mut h = h.borrow_mut();
            h.0 = h.0.saturating_sub(1);
            if h.0 == 0 {
                if let Some(mask) = h.1.take() {
                    set(0, &mask);
                }
            }
        });
    }
}

#[cfg(not(target_os = "linux"))]
mod affinity {
    pub fn core_for_this_thread() -> Option<usize> {
        None
    }
    pub fn pin_process(_pid: u32, _core: usize) {}
    pub fn hold(_core: usize) {}
    pub fn release() {}
}

impl Worker {
    fn spawn(python: &std::path::Path) -> Result<Worker, String> {
        let script = worker_script();
        let mut child = Command::new(python)
            .arg(&script)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| format!("starting {} {}: {e}", python.display(), script.display()))?;
        let stdin = child.stdin.take().ok_or("the worker has no stdin")?;
        let stdout = BufReader::new(child.stdout.take().ok_or("the worker has no stdout")?);
        let core = affinity::core_for_this_thread();
        if let Some(c) = core {
            affinity::pin_process(child.id(), c);
        }
        let statm = std::fs::File::open(format!("/proc/{}/statm", child.id())).ok();
        Ok(Worker {
            statm,
            child,
            stdin,
            stdout,
            dead: false,
            core,
        })
    }

    /// Kill the worker for `why` (it is then dead; its environments fail).
    fn kill(&mut self, why: String) -> String {
        self.dead = true;
        let _ = self.child.kill();
        let _ = self.child.wait();
        why
    }

    /// Send one request and read its reply, (tag, body), or the worker's
    /// error, under `limits`: a reply later than the deadline, or a worker
    /// grown past the memory cap, kills the worker.
    fn call_limited(&mut self, request: &[u8], limits: Limits) -> Result<(u8, Vec<u8>), String> {
        use std::os::fd::AsRawFd;
        self.send(request)?;
        if self.stdout.buffer().is_empty()
            && !readable_within(self.stdout.get_ref().as_raw_fd(), limits.deadline)
        {
            return Err(self.kill(format!(
                "the Python worker did not answer within {:.0} s (step_timeout_s): taken for hung and killed",
                limits.deadline.as_secs_f64()
            )));
        }
        let reply = self.receive();
        // After every request, so that the episode that grew it is the one
        // retried (and the next env on this thread gets a fresh worker).
        if let Some(kb) = self.statm.as_ref().and_then(resident_kb) {
            if kb > limits.memory_cap_kb {
                return Err(self.kill(format!(
                    "the Python worker grew to {} MB, past the memory cap of {} MB (memory_cap_mb): killed",
                    kb / 1024,
                    limits.memory_cap_kb / 1024
                )));
            }
        }
        reply
    }

    fn send(&mut self, request: &[u8]) -> Result<(), String> {
        // One write per frame: one system call per request.
        let mut frame = Vec::with_capacity(4 + request.len());
        frame.extend_from_slice(&(request.len() as u32).to_le_bytes());
        frame.extend_from_slice(request);
        self.stdin
            .write_all(&frame)
            .and_then(|_| self.stdin.flush())
            .map_err(|e| self.died(e))
    }

    fn receive(&mut self) -> Result<(u8, Vec<u8>), String> {
        let mut head = [0u8; 4];
        self.stdout
            .read_exact(&mut head)
            .map_err(|e| self.died(e))?;
        let mut body = vec![0u8; u32::from_le_bytes(head) as usize];
        self.stdout
            .read_exact(&mut body)
            .map_err(|e| self.died(e))?;
        match body.first() {
            Some(b'E') => Err(String::from_utf8_lossy(&body[1..]).trim_end().to_string()),
            Some(&tag) => Ok((tag, body[1..].to_vec())),
            None => Err("the worker sent an empty reply".into()),
        }
    }

    fn died(&mut self, e: std::io::Error) -> String {
        self.dead = true;
        let status = self
            .child
            .try_wait()
            .ok()
            .flatten()
            .map_or_else(|| "still running".to_string(), |s| s.to_string());
        format!("the Python worker stopped answering ({e}; process: {status})")
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        if self.dead {
            let _ = self.child.kill();
            let _ = self.child.wait();
            return;
        }
        let _ = self.stdin.write_all(&1u32.to_le_bytes());
        let _ = self.stdin.write_all(b"X");
        let _ = self.stdin.flush();
        let _ = self.child.wait();
    }
}

thread_local! {
    /// This thread's workers, one per interpreter, each started on first use.
    static WORKERS: std::cell::RefCell<HashMap<PathBuf, Arc<Mutex<Worker>>>> =
        std::cell::RefCell::new(HashMap::new());
}

fn thread_worker(python: &std::path::Path) -> Result<Arc<Mutex<Worker>>, String> {
    WORKERS.with(|w| {
        let mut w = w.borrow_mut();
        // A worker that died is replaced for the environments made after it.
        let alive = w
            .get(python)
            .is_some_and(|x| x.lock().map(|x| !x.dead).unwrap_or(false));
        if !alive {
            w.insert(
                python.to_path_buf(),
                Arc::new(Mutex::new(Worker::spawn(python)?)),
            );
        }
        w.get(python)
            .cloned()
            .ok_or_else(|| "no worker".to_string())
    })
}

/// A Python environment hosted by this thread's worker.
pub struct PyEnv {
    worker: Arc<Mutex<Worker>>,
    /// The thread it was made on holds its core pinned while it lives.
    pinned: Option<std::thread::ThreadId>,
    id: u32,
    spec: EnvSpec,
    failure: Option<String>,
    /// The failure was the worker's (it crashed, hung or leaked), not the env's.
    transient: bool,
    limits: Limits,
    retries: usize,
    zeros: Observation,
}

#[derive(serde::Deserialize)]
struct WorkerSpec {
    env_id: u32,
    observation: Vec<(String, usize)>,
    action_dims: usize,
    max_steps: usize,
    fps: f64,
}

/// How the worker reads a Python environment (`--env-config FILE.json`, or a
/// pipeline config's `[env]` table). Every field is optional; unknown fields
/// are refused, so a misspelt one is an error, not a silent default.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// The Python interpreter that hosts it (e.g. a venv with the env's
    /// packages); default `$DEMO_SCORE_PYTHON`, else the project venv's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub python: Option<PathBuf>,
    /// The observation entries to read, each to the feature key it becomes
    /// (`{"agent_pos": "observation.state"}`). Default: an array observation
    /// is `observation.state`, a dict's entry `k` is `observation.k`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub observation: Option<std::collections::BTreeMap<String, String>>,
    /// The `info` entry that says success (default: `is_success`, then `success`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub success_key: Option<String>,
    /// Count a step whose reward is at least this as success, instead of `info`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub success_reward: Option<f64>,
    /// Episode length in steps (default: the env's `max_episode_steps`, else 1000).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_steps: Option<usize>,
    /// Control rate recorded in datasets (default: the env's `render_fps`, else 50).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fps: Option<f64>,
    /// Keyword arguments of the env's constructor (`gym.make` or the factory).
    #[serde(skip_serializing_if = "serde_json::Map::is_empty")]
    pub kwargs: serde_json::Map<String, serde_json::Value>,
    /// Seconds a worker may take to answer one request (a reset or a step)
    /// before it is taken for hung and killed (default 120).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub step_timeout_s: Option<f64>,
    /// Resident memory, in MB, past which a worker is taken for leaking and
    /// killed (default 8192; checked after every request).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub memory_cap_mb: Option<f64>,
    /// How many times an episode whose worker crashed, hung or passed the
    /// memory cap is played again, with the same seed, on a fresh worker
    /// (default 2); then it is recorded as lost and the run goes on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub episode_retries: Option<usize>,
}

/// [`EnvConfig::step_timeout_s`]'s default.
pub const STEP_TIMEOUT_S: f64 = 120.0;
/// [`EnvConfig::memory_cap_mb`]'s default.
pub const MEMORY_CAP_MB: f64 = 8192.0;
/// [`EnvConfig::episode_retries`]'s default.
pub const EPISODE_RETRIES: usize = 2;

impl EnvConfig {
    /// Check the fields against each other.
    pub fn validate(&self) -> Result<(), SimError> {
        if self.success_key.is_some() && self.success_reward.is_some() {
            return Err(SimError::bad(
                "give success_key or success_reward, not both",
            ));
        }
        if self.max_steps == Some(0) {
            return Err(SimError::bad("max_steps must be positive"));
        }
        if let Some(f) = self.fps {
            if !(f > 0.0 && f.is_finite()) {
                return Err(SimError::bad(format!("fps must be positive, got {f}")));
            }
        }
        if let Some(r) = self.success_reward {
            if !r.is_finite() {
                return Err(SimError::bad(format!(
                    "success_reward must be finite, got {r}"
                )));
            }
        }
        for (name, v) in [
            ("step_timeout_s", self.step_timeout_s),
            ("memory_cap_mb", self.memory_cap_mb),
        ] {
            if let Some(v) = v {
                if !(v > 0.0 && v.is_finite()) {
                    return Err(SimError::bad(format!("{name} must be positive, got {v}")));
                }
            }
        }
        Ok(())
    }

    /// Read a JSON file (bad input names the file and the field).
    pub fn from_json_file(path: &std::path::Path) -> Result<EnvConfig, SimError> {
        let at = |e: &dyn std::fmt::Display| SimError::bad(format!("{}: {e}", path.display()));
        let text = std::fs::read_to_string(path).map_err(|e| at(&e))?;
        let c: EnvConfig = serde_json::from_str(&text).map_err(|e| at(&e))?;
        c.validate().map_err(|e| at(&e))?;
        Ok(c)
    }
}

/// The per-task settings `make` passes to the worker (see `tools/gym_worker.py`):
/// set with [`set_config`] before environments are made.
fn configs() -> &'static Mutex<HashMap<String, EnvConfig>> {
    static CONFIGS: OnceLock<Mutex<HashMap<String, EnvConfig>>> = OnceLock::new();
    CONFIGS.get_or_init(Default::default)
}

/// How the worker reads `task`'s observations and success, for every
/// environment of `task` made after this.
pub fn set_config(task: &str, config: EnvConfig) {
    configs()
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .insert(task.to_string(), config);
}

/// `task`'s config as [`set_config`] left it (the defaults if none).
pub fn config(task: &str) -> EnvConfig {
    configs()
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .get(task)
        .cloned()
        .unwrap_or_default()
}

impl PyEnv {
    /// The same environment under another task name (in its spec, and so in
    /// the datasets recorded from it).
    pub fn named(mut self, name: &'static str) -> PyEnv {
        self.spec.name = name;
        self
    }

    /// Make `task` in this thread's worker.
    ///
    /// An exception the environment's own code raised while being made (an
    /// unknown id, a missing module, a bad argument) is the user's to fix
    /// ([`SimError::BadInput`]); a worker that could not start or died is not.
    pub fn make(task: &str) -> Result<PyEnv, SimError> {
        let config = config(task);
        let python = config.python.clone().unwrap_or_else(interpreter);
        let worker = thread_worker(&python).map_err(SimError::Runtime)?;
        let request = serde_json::json!({"env": task, "config": config}).to_string();
        let mut frame = b"M".to_vec();
        frame.extend_from_slice(request.as_bytes());
        let (reply, dead) = {
            let mut w = worker
                .lock()
                .map_err(|_| SimError::runtime("the worker's lock is poisoned"))?;
            let r = w.call_limited(&frame, Limits::of(&config));
            (r, w.dead)
        };
        let (tag, body) = reply.map_err(|e| {
            let m = format!("making {task}: {e}");
            if dead {
                SimError::Runtime(m)
            } else {
                SimError::BadInput(m)
            }
        })?;
        if tag != b'K' {
            return Err(SimError::runtime(format!(
                "making {task}: unexpected reply {:?}",
                tag as char
            )));
        }
        let s: WorkerSpec = serde_json::from_slice(&body)
            .map_err(|e| SimError::runtime(format!("making {task}: unreadable spec ({e})")))?;
        let spec = EnvSpec {
            name: intern(task),
            observation: s.observation.iter().map(|(k, d)| (intern(k), *d)).collect(),
            action_dims: s.action_dims,
            max_steps: s.max_steps,
            fps: s.fps,
        };
        let zeros = Observation(
            spec.observation
                .iter()
                .map(|(_, d)| vec![0.0; *d])
                .collect(),
        );
        let core = worker.lock().ok().and_then(|w| w.core);
        if let Some(c) = core {
            affinity::hold(c);
        }
        Ok(PyEnv {
            worker,
            pinned: core.map(|_| std::thread::current().id()),
            id: s.env_id,
            spec,
            failure: None,
            transient: false,
            limits: Limits::of(&config),
            retries: config.episode_retries.unwrap_or(EPISODE_RETRIES),
            zeros,
        })
    }

    fn split(&self, flat: &[u8]) -> Observation {
        let values: Vec<f32> = flat
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let mut out = Vec::with_capacity(self.spec.observation.len());
        let mut at = 0;
        for (_, d) in &self.spec.observation {
            out.push(
                values
                    .get(at..at + d)
                    .map_or_else(|| vec![0.0; *d], <[f32]>::to_vec),
            );
            at += d;
        }
        Observation(out)
    }

    fn call(&mut self, frame: &[u8]) -> Option<(u8, Vec<u8>)> {
        if self.failure.is_some() {
            return None;
        }
        let (reply, dead) = match self.worker.lock() {
            Ok(mut w) => {
                let r = w.call_limited(frame, self.limits);
                (r, w.dead)
            }
            Err(_) => (Err("the worker's lock is poisoned".into()), false),
        };
        match reply {
            Ok(r) => Some(r),
            Err(e) => {
                // A dead worker (crashed, or killed as hung or leaking) may
                // play the same seed through on a fresh one; an exception
                // the env raised would raise again.
                self.transient = dead;
                self.failure = Some(e);
                None
            }
        }
    }
}

impl Drop for PyEnv {
    fn drop(&mut self) {
        // The worker outlives its environments: free this one there.
        let mut frame = b"D".to_vec();
        frame.extend_from_slice(&self.id.to_le_bytes());
        if let Ok(mut w) = self.worker.lock() {
            if !w.dead {
                let _ = w.call_limited(&frame, self.limits);
            }
        }
        if self.pinned == Some(std::thread::current().id()) {
            affinity::release();
        }
    }
}

impl Env for PyEnv {
    fn spec(&self) -> EnvSpec {
        self.spec.clone()
    }

    fn reset(&mut self, seed: u64) -> Observation {
        let mut frame = b"R".to_vec();
        frame.extend_from_slice(&self.id.to_le_bytes());
        frame.extend_from_slice(&seed.to_le_bytes());
        match self.call(&frame) {
            Some((b'O', body)) => self.split(&body),
            _ => self.zeros.clone(),
        }
    }

    fn step(&mut self, action: &[f32]) -> Step {
        let mut frame = Vec::with_capacity(5 + 4 * action.len());
        frame.push(b'S');
        frame.extend_from_slice(&self.id.to_le_bytes());
        for a in action {
            frame.extend_from_slice(&a.to_le_bytes());
        }
        match self.call(&frame) {
            Some((b'T', body)) if body.len() >= 6 => Step {
                reward: f32::from_le_bytes([body[0], body[1], body[2], body[3]]),
                done: body[4] != 0,
                success: body[5] != 0,
                observation: self.split(&body[6..]),
            },
            _ => {
                if self.failure.is_none() {
                    self.failure = Some("the worker sent a malformed step reply".into());
                }
                Step {
                    observation: self.zeros.clone(),
                    reward: 0.0,
                    done: true,
                    success: false,
                }
            }
        }
    }

    fn failure(&self) -> Option<String> {
        self.failure.clone()
    }

    fn failure_is_transient(&self) -> bool {
        self.failure.is_some() && self.transient
    }

    fn retries(&self) -> usize {
        self.retries
    }
}

/// An environment that could not be made: it fails at once, naming why, so
/// the runner reports that episode instead of panicking.
pub struct FailedEnv {
    spec: EnvSpec,
    why: String,
}

impl FailedEnv {
    /// An env of `spec`'s shape that fails with `why`.
    pub fn new(spec: EnvSpec, why: impl Into<String>) -> FailedEnv {
        FailedEnv {
            spec,
            why: why.into(),
        }
    }
}

impl Env for FailedEnv {
    fn spec(&self) -> EnvSpec {
        self.spec.clone()
    }
    fn reset(&mut self, _seed: u64) -> Observation {
        Observation(
            self.spec
                .observation
                .iter()
                .map(|(_, d)| vec![0.0; *d])
                .collect(),
        )
    }
    fn step(&mut self, _action: &[f32]) -> Step {
        Step {
            observation: self.reset(0),
            reward: 0.0,
            done: true,
            success: false,
        }
    }
    fn failure(&self) -> Option<String> {
        Some(self.why.clone())
    }
}
