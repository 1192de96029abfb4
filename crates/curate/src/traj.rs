//! The trajectory classifier (`--classifier trajectory`): a small transformer
//! encoder over the first N states of an episode, mean-pooled to one success
//! logit (DESIGN.md §5: d 8, 2 heads, 2 layers, ff 8, dropout 0.3, sinusoidal
//! positions, first 100 steps, batch 32, fixed threshold 0.5). Built on tch.

use demo_score_data::DataError;
use tch::nn::{self, Module, OptimizerConfig};
use tch::{Device, Kind, Tensor};

use crate::config::{CurateConfig, Selection, Threshold};
use crate::features::StateMatrix;
use crate::rng::Rng;
use crate::selection::{auroc, held_out_criterion, CandidateReport, Progress};

const D_MODEL: i64 = 8;
const HEADS: i64 = 2;
const LAYERS: usize = 2;
const D_FF: i64 = 8;

pub(crate) struct Inputs<'a> {
    pub demos: &'a StateMatrix,
    pub sets: &'a [StateMatrix],
    pub labels: &'a [Vec<f32>],
    pub candidates: &'a [(usize, Vec<usize>)],
    pub val: &'a (usize, Vec<usize>),
    pub names: &'a [String],
}

struct EncoderLayer {
    qkv: nn::Linear,
    out: nn::Linear,
    ff1: nn::Linear,
    ff2: nn::Linear,
    norm1: nn::LayerNorm,
    norm2: nn::LayerNorm,
}

/// Post-norm encoder layer, as `torch.nn.TransformerEncoderLayer` (norm_first=False).
impl EncoderLayer {
    fn new(p: nn::Path) -> Self {
        EncoderLayer {
            qkv: nn::linear(
                &p / "self_attn_in",
                D_MODEL,
                3 * D_MODEL,
                Default::default(),
            ),
            out: nn::linear(&p / "self_attn_out", D_MODEL, D_MODEL, Default::default()),
            ff1: nn::linear(&p / "linear1", D_MODEL, D_FF, Default::default()),
            ff2: nn::linear(&p / "linear2", D_FF, D_MODEL, Default::default()),
            norm1: nn::layer_norm(&p / "norm1", vec![D_MODEL], Default::default()),
            norm2: nn::layer_norm(&p / "norm2", vec![D_MODEL], Default::default()),
        }
    }

    /// `x`: (B, T, D); `key_pad`: (B, 1, 1, T) additive mask (0 or −inf);
    /// `drop`: the training step's dropout, `None` in evaluation.
    fn forward(&self, x: &Tensor, key_pad: &Tensor, drop: &mut Option<&mut Dropout>) -> Tensor {
        let (b, t, _) = x.size3().expect("(B, T, D) input");
        let dh = D_MODEL / HEADS;
        let qkv = self
            .qkv
            .forward(x)
            .view([b, t, 3, HEADS, dh])
            .permute([2, 0, 3, 1, 4]);
        let (q, k, v) = (qkv.get(0), qkv.get(1), qkv.get(2));
        let att = apply(
            drop,
            (q.matmul(&k.transpose(-2, -1)) / (dh as f64).sqrt() + key_pad)
                .softmax(-1, Kind::Float),
        );
        let y = att
            .matmul(&v)
            .transpose(1, 2)
            .contiguous()
            .view([b, t, D_MODEL]);
        let x = self.norm1.forward(&(x + apply(drop, self.out.forward(&y))));
        let ff = self.ff2.forward(&apply(drop, self.ff1.forward(&x).relu()));
        self.norm2.forward(&(&x + apply(drop, ff)))
    }
}

/// LibTorch's random generator is global, so candidates trained on
/// different threads would draw each other's dropout masks in whatever order
/// the threads ran. Every mask is instead drawn under this lock with the
/// global generator re-seeded from the candidate's own stream: the same bits
/// on any number of threads.
static TORCH_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Run `f` with LibTorch's global generator seeded to `seed`, alone.
fn seeded<T>(seed: u64, f: impl FnOnce() -> T) -> T {
    let _alone = TORCH_RNG.lock().unwrap_or_else(|e| e.into_inner());
    tch::manual_seed(seed as i64);
    f()
}

/// Inverted dropout with masks from one candidate's stream.
struct Dropout {
    p: f64,
    rng: Rng,
}

impl Dropout {
    fn apply(&mut self, t: Tensor) -> Tensor {
        if self.p <= 0.0 {
            return t;
        }
        let keep = seeded(self.rng.next_u64(), || {
            Tensor::rand_like(&t).ge(self.p).to_kind(Kind::Float)
        });
        t * keep / (1.0 - self.p)
    }
}

/// `t` through `drop` in training, unchanged in evaluation.
fn apply(drop: &mut Option<&mut Dropout>, t: Tensor) -> Tensor {
    match drop {
        Some(d) => d.apply(t),
        None => t,
    }
}

struct TrajectoryNet {
    input: nn::Linear,
    layers: Vec<EncoderLayer>,
    head: nn::Linear,
    positions: Tensor,
}

fn sinusoidal(n: i64, d: i64) -> Tensor {
    let mut v = vec![0f32; (n * d) as usize];
    for pos in 0..n {
        for i in 0..d / 2 {
            let angle = pos as f64 / 10000f64.powf(2.0 * i as f64 / d as f64);
            v[(pos * d + 2 * i) as usize] = angle.sin() as f32;
            v[(pos * d + 2 * i + 1) as usize] = angle.cos() as f32;
        }
    }
    Tensor::from_slice(&v).view([n, d])
}

impl TrajectoryNet {
    fn new(p: &nn::Path, input_dims: i64, steps: i64) -> Self {
        TrajectoryNet {
            input: nn::linear(p / "input_proj", input_dims, D_MODEL, Default::default()),
            layers: (0..LAYERS)
                .map(|l| EncoderLayer::new(p / "encoder" / "layers" / l))
                .collect(),
            head: nn::linear(p / "head", D_MODEL, 1, Default::default()),
            positions: sinusoidal(steps, D_MODEL),
        }
    }

    /// `x`: (B, T, in); `valid`: (B, T) 1.0 where a real step; `drop`: the
    /// training step's dropout (`None` evaluates). Returns logits (B).
    fn forward(&self, x: &Tensor, valid: &Tensor, mut drop: Option<&mut Dropout>) -> Tensor {
        let mut h = apply(&mut drop, self.input.forward(x) + &self.positions);
        let key_pad = ((valid - 1.0) * 1e9).unsqueeze(1).unsqueeze(1);
        for layer in &self.layers {
            h = layer.forward(&h, &key_pad, &mut drop);
        }
        let w = valid.unsqueeze(-1);
        let pooled = (h * &w).sum_dim_intlist([1i64].as_slice(), false, Kind::Float)
            / w.sum_dim_intlist([1i64].as_slice(), false, Kind::Float)
                .clamp_min(1.0);
        self.head.forward(&pooled).squeeze_dim(-1)
    }
}

/// The first `steps` states of each listed episode, zero-padded, with a validity mask.
fn batch(m: &StateMatrix, episodes: &[usize], steps: usize) -> (Tensor, Tensor) {
    let d = m.dims;
    let mut x = vec![0f32; episodes.len() * steps * d];
    let mut valid = vec![0f32; episodes.len() * steps];
    for (b, &e) in episodes.iter().enumerate() {
        let len = m.episode_len(e).min(steps);
        let src = m.episode(e);
        x[b * steps * d..b * steps * d + len * d].copy_from_slice(&src[..len * d]);
        valid[b * steps..b * steps + len]
            .iter_mut()
            .for_each(|v| *v = 1.0);
    }
    let n = episodes.len() as i64;
    (
        Tensor::from_slice(&x).view([n, steps as i64, d as i64]),
        Tensor::from_slice(&valid).view([n, steps as i64]),
    )
}

fn probs(net: &TrajectoryNet, m: &StateMatrix, episodes: &[usize], steps: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(episodes.len());
    tch::no_grad(|| {
        for chunk in episodes.chunks(256) {
            let (x, v) = batch(m, chunk, steps);
            let p = net.forward(&x, &v, None).sigmoid();
            out.extend(Vec::<f32>::try_from(&p).unwrap_or_default());
        }
    });
    out
}

type Scored = (usize, Vec<CandidateReport>, f32, Vec<f32>, Vec<Vec<f32>>);

/// The held-out rollouts (each candidate's thread makes its own tensors:
/// LibTorch tensors cannot be shared between threads).
struct HeldOut<'a> {
    set: &'a StateMatrix,
    episodes: &'a [usize],
    labels: &'a [f32],
}

/// One candidate's classifier: its report and its best epoch's weights.
struct Trained {
    report: CandidateReport,
    best: nn::VarStore,
}

/// Train candidate `k`, keeping the epoch the held-out rollouts like best.
fn train_candidate(
    k: usize,
    inp: &Inputs,
    val: &HeldOut,
    cfg: &CurateConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Trained, DataError> {
    let steps = cfg.traj_steps.max(1);
    let epochs = cfg.epochs();
    let (set, eps) = &inp.candidates[k];
    let mut rng = Rng::derive(cfg.seed, 1000 + k as u64);
    let dims = inp.demos.dims as i64;
    let (vx, vv) = batch(val.set, val.episodes, steps);
    let vy = Tensor::from_slice(val.labels);
    // Initialisation from the candidate's own seed, alone on LibTorch's generator.
    let (vs, net, best_vs) = seeded(cfg.seed.wrapping_mul(1000) + k as u64, || {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = TrajectoryNet::new(&vs.root(), dims, steps as i64);
        let best_vs = nn::VarStore::new(Device::Cpu);
        let _ = TrajectoryNet::new(&best_vs.root(), dims, steps as i64);
        (vs, net, best_vs)
    });
    let mut best_vs = best_vs;
    let mut drop = Dropout {
        p: cfg.dropout as f64,
        rng: Rng::derive(cfg.seed, 2000 + k as u64),
    };
    let mut opt = nn::AdamW {
        wd: cfg.weight_decay as f64,
        ..Default::default()
    }
    .build(&vs, cfg.lr as f64)
    .map_err(|e| DataError::runtime("building the optimiser", e))?;
    let m = &inp.sets[*set];
    let mut order = eps.clone();
    // (BCE, AUROC, epoch) of the best epoch so far.
    let mut best = (f64::INFINITY, None, 0usize);
    let mut curve = Vec::with_capacity(epochs);
    for epoch in 0..epochs {
        rng.shuffle(&mut order);
        for chunk in order.chunks(cfg.traj_batch.max(1)) {
            let (x, v) = batch(m, chunk, steps);
            let y: Vec<f32> = chunk.iter().map(|&e| inp.labels[*set][e]).collect();
            let w: Vec<f32> = y.iter().map(|&l| cfg.state_weight(l)).collect();
            let (y, w) = (Tensor::from_slice(&y), Tensor::from_slice(&w));
            let logits = net.forward(&x, &v, Some(&mut drop));
            let loss = logits.binary_cross_entropy_with_logits::<Tensor>(
                &y,
                Some(w),
                None,
                tch::Reduction::Mean,
            );
            opt.backward_step(&loss);
        }
        let (loss, auc) = tch::no_grad(|| {
            let logits = net.forward(&vx, &vv, None);
            let loss = logits
                .binary_cross_entropy_with_logits::<Tensor>(&vy, None, None, tch::Reduction::Mean)
                .double_value(&[]);
            let auc = (cfg.select == Selection::Auc).then(|| {
                let scores = Vec::<f32>::try_from(logits.flatten(0, -1)).unwrap_or_default();
                auroc(&scores, val.labels)
            });
            (loss, auc)
        });
        curve.push(loss);
        if held_out_criterion(loss, auc) < held_out_criterion(best.0, best.1) {
            best = (loss, auc, epoch + 1);
            best_vs
                .copy(&vs)
                .map_err(|e| DataError::runtime("saving the best epoch", e))?;
        }
        progress(Progress {
            candidate: k,
            epoch: epoch + 1,
            epochs,
            val_loss: loss,
        });
    }
    Ok(Trained {
        report: CandidateReport {
            checkpoint: *set,
            name: inp.names[k].clone(),
            train_rollouts: eps.len(),
            train_states: eps.iter().map(|&e| m.episode_len(e).min(steps)).sum(),
            train_successes: eps.iter().filter(|&&e| inp.labels[*set][e] >= 0.5).count(),
            best_epoch: best.2,
            best_loss: best.0,
            best_auc: best.1,
            curve,
        },
        best: best_vs,
    })
}

/// Train one trajectory classifier per candidate, choose by held-out BCE (or
/// AUROC of the held-out rollouts' probabilities), and
/// score demos and every rollout set. Returns (chosen, reports, γ, demo scores,
/// per-set rollout scores).
pub(crate) fn train_and_score(
    inp: &Inputs,
    cfg: &CurateConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Scored, DataError> {
    let steps = cfg.traj_steps.max(1);
    let (val_set, val_eps) = (inp.val.0, &inp.val.1);
    let val_labels: Vec<f32> = val_eps.iter().map(|&e| inp.labels[val_set][e]).collect();
    let val = HeldOut {
        set: &inp.sets[val_set],
        episodes: val_eps,
        labels: &val_labels,
    };
    // Candidates train on their own threads, each with one LibTorch thread:
    // the intra-op pool would only oversubscribe the cores for tensors this
    // small, and one thread per candidate makes the sums' order, so the
    // result, the same for any thread count.
    let threads = if cfg.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        cfg.threads
    }
    .clamp(1, inp.candidates.len().max(1));
    let torch_threads = tch::get_num_threads();
    tch::set_num_threads(1);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut results: Vec<(usize, Result<Trained, DataError>)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        if k >= inp.candidates.len() {
                            return done;
                        }
                        done.push((k, train_candidate(k, inp, &val, cfg, progress)));
                    }
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap_or_default())
            .collect()
    });
    tch::set_num_threads(torch_threads);
    if results.len() != inp.candidates.len() {
        return Err(DataError::runtime(
            "trajectory classifier",
            "a candidate's training thread panicked",
        ));
    }
    results.sort_by_key(|r| r.0);
    let mut best_overall: Option<(f64, usize, nn::VarStore)> = None;
    let mut reports = Vec::new();
    for (k, r) in results {
        let t = r?;
        let criterion = held_out_criterion(t.report.best_loss, t.report.best_auc);
        reports.push(t.report);
        // Strictly better only: ties keep the earlier candidate.
        if best_overall.as_ref().is_none_or(|b| criterion < b.0) {
            best_overall = Some((criterion, k, t.best));
        }
    }
    let (_, chosen, vs) =
        best_overall.ok_or_else(|| DataError::runtime("trajectory classifier", "no candidates"))?;
    let net = TrajectoryNet::new(&vs.root(), inp.demos.dims as i64, steps as i64);
    let gamma = match cfg.threshold {
        Threshold::Fixed(v) => v,
        _ => 0.5,
    };
    let all = |m: &StateMatrix| (0..m.episodes()).collect::<Vec<_>>();
    let demo_scores = probs(&net, inp.demos, &all(inp.demos), steps);
    let rollout = inp
        .sets
        .iter()
        .map(|m| probs(&net, m, &all(m), steps))
        .collect();
    Ok((chosen, reports, gamma, demo_scores, rollout))
}
