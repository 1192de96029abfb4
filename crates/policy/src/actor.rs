//! A checkpoint acting step by step, in one episode ([`Actor`]) or in many at
//! once ([`BatchActor`]), simulator-agnostic (`demo-score-experiment` adapts
//! them to `demo_score_sim`'s policies).

use std::collections::VecDeque;

use crate::config::PolicyConfig;
use crate::model::{CheckpointMeta, Loaded};
use crate::rng::{PerEpisode, Rng};
use crate::vision;

/// One camera image as a policy receives it: RGB bytes, rows top to bottom.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    /// height × width × 3 bytes.
    pub pixels: &'a [u8],
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
}

/// One episode's acting state: the observation history, the actions queued
/// from the last chunk (or, with ACT's temporal ensembling, the chunks that
/// cover the coming steps) and the episode's sampling noise. It executes
/// `action_horizon` actions of each sampled chunk (those starting at the
/// current step: index To − 1 of a diffusion chunk, 0 of an ACT chunk).
/// [`Actor`] drives one episode; [`BatchActor`] drives many with one network
/// call per step for every episode that needs a chunk.
struct Slot {
    history: VecDeque<Vec<f32>>,
    /// The camera's frames of the history, centre-cropped (a policy that sees one).
    seen: VecDeque<Vec<u8>>,
    queue: VecDeque<Vec<f32>>,
    /// The chunk being executed (coherent sampling compares the next with it).
    last_chunk: Option<Vec<f32>>,
    /// Temporal ensembling: (step the chunk was predicted at, chunk).
    chunks: VecDeque<(usize, Vec<f32>)>,
    step: usize,
    rng: Rng,
    seed_salt: u64,
}

fn ensemble_coeff(meta: &CheckpointMeta) -> Option<f64> {
    match &meta.config {
        PolicyConfig::Act(c) => c.temporal_ensemble_coeff,
        PolicyConfig::Diffusion(_) => None,
    }
}

/// Append this step's entry to a history of the last `to`: the first entry
/// of an episode fills the whole history (Diffusion Policy's padding).
fn push_history<T: Clone>(history: &mut VecDeque<T>, entry: T, to: usize) {
    if history.is_empty() {
        for _ in 0..to {
            history.push_back(entry.clone());
        }
    } else {
        history.push_back(entry);
        while history.len() > to {
            history.pop_front();
        }
    }
}

impl Slot {
    fn new(seed_salt: u64) -> Slot {
        Slot {
            history: VecDeque::new(),
            seen: VecDeque::new(),
            queue: VecDeque::new(),
            last_chunk: None,
            chunks: VecDeque::new(),
            step: 0,
            rng: crate::rng::seeded(seed_salt),
            seed_salt,
        }
    }

    fn reset(&mut self, seed: u64) {
        self.history.clear();
        self.seen.clear();
        self.queue.clear();
        self.last_chunk = None;
        self.chunks.clear();
        self.step = 0;
        self.rng = crate::rng::seeded(seed ^ self.seed_salt.rotate_left(17));
    }

    /// Record this step's observation (the features concatenated,
    /// unnormalised) and, for a policy that sees a camera, its frame.
    fn observe(&mut self, meta: &CheckpointMeta, obs: &[f32], frame: Option<Frame<'_>>) {
        if let Some(v) = meta.config.vision() {
            let [h, w] = v.image_size;
            let [ch, cw] = v.crop_size;
            let resized = match frame {
                Some(f) if f.pixels.len() == f.height * f.width * 3 => {
                    vision::resize(f.pixels, (f.height, f.width), (h, w))
                }
                // A caller that gives no frame gets a black one: rollouts
                // check before acting that the task renders the camera.
                _ => vec![0; h * w * 3],
            };
            let mut crop = Vec::with_capacity(ch * cw * 3);
            vision::crop_into(
                &resized,
                w,
                vision::crop_origin(v, None),
                (ch, cw),
                &mut crop,
            );
            push_history(&mut self.seen, crop, meta.config.obs_horizon());
        }
        let mut o: Vec<f32> = obs.iter().take(meta.shapes.obs_dims).copied().collect();
        meta.obs_norm.normalize(&mut o);
        if meta.success_flag {
            o.push(1.0); // condition on success at evaluation
        }
        push_history(&mut self.history, o, meta.config.obs_horizon());
    }

    /// The chunks this step needs sampled: (observation history, its
    /// frames, how many).
    fn request(&self, meta: &CheckpointMeta) -> Option<(Vec<f32>, Vec<u8>, usize)> {
        let hist = || self.history.iter().flatten().copied().collect::<Vec<f32>>();
        let seen = || self.seen.iter().flatten().copied().collect::<Vec<u8>>();
        if ensemble_coeff(meta).is_some() {
            return Some((hist(), seen(), 1));
        }
        if !self.queue.is_empty() {
            return None;
        }
        let k = meta.config.coherent_samples();
        let many = self.last_chunk.is_some() && k > 1;
        Some((hist(), seen(), if many { k } else { 1 }))
    }

    /// Take the sampled chunks for this step's request.
    fn receive(&mut self, meta: &CheckpointMeta, mut sampled: Vec<Vec<f32>>) {
        let a = meta.shapes.action_dims;
        if ensemble_coeff(meta).is_some() {
            let horizon = meta.config.pred_horizon();
            self.chunks.push_back((self.step, sampled.swap_remove(0)));
            while self
                .chunks
                .front()
                .is_some_and(|(t, _)| t + horizon <= self.step)
            {
                self.chunks.pop_front();
            }
            return;
        }
        let executed = meta.config.action_horizon();
        let chunk = match self.last_chunk.take() {
            Some(prev) if sampled.len() > 1 => most_coherent(sampled, &prev, executed, a),
            _ => sampled.into_iter().next().unwrap_or_default(),
        };
        let (start, horizon) = (meta.config.obs_horizon() - 1, meta.config.pred_horizon());
        let end = (start + executed).min(horizon);
        for k in start..end.min(chunk.len() / a.max(1)) {
            self.queue.push_back(chunk[k * a..(k + 1) * a].to_vec());
        }
        self.last_chunk = Some(chunk);
    }

    /// This step's action.
    fn emit(&mut self, meta: &CheckpointMeta, action: &mut [f32]) {
        let a = meta.shapes.action_dims;
        if let Some(coeff) = ensemble_coeff(meta) {
            let mut acc = vec![0f64; a];
            let mut total = 0f64;
            for (i, (t, chunk)) in self.chunks.iter().enumerate() {
                let k = self.step - t;
                let w = (-coeff * i as f64).exp();
                for (s, v) in acc.iter_mut().zip(&chunk[k * a..(k + 1) * a]) {
                    *s += w * *v as f64;
                }
                total += w;
            }
            for (dst, s) in action.iter_mut().zip(acc) {
                *dst = (s / total) as f32;
            }
        } else if let Some(next) = self.queue.pop_front() {
            for (dst, v) in action.iter_mut().zip(next) {
                *dst = v;
            }
        }
        self.step += 1;
    }
}

/// A checkpoint acting in one episode at a time.
pub struct Actor {
    policy: Loaded,
    slot: Slot,
}

impl Actor {
    /// Act with `policy`; `seed_salt` separates this actor's sampling noise from others'.
    pub fn new(policy: Loaded, seed_salt: u64) -> Actor {
        Actor {
            policy,
            slot: Slot::new(seed_salt),
        }
    }

    /// Start an episode; the sampling noise of the episode follows from `seed`.
    pub fn reset(&mut self, seed: u64) {
        self.slot.reset(seed);
    }

    /// `obs`: the observation features concatenated (unnormalised).
    pub fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        self.act_seeing(obs, None, action);
    }

    /// [`Actor::act`] for a policy that sees a camera: `frame` is this
    /// step's image of the config's camera, at any size (resized here).
    pub fn act_seeing(&mut self, obs: &[f32], frame: Option<Frame<'_>>, action: &mut [f32]) {
        let meta = &self.policy.meta;
        self.slot.observe(meta, obs, frame);
        if let Some((hist, seen, k)) = self.slot.request(meta) {
            let sampled = self
                .policy
                .sample_rows_seeing(&[(&hist, &seen, k)], &mut self.slot.rng)
                .swap_remove(0);
            self.slot.receive(meta, sampled);
        }
        self.slot.emit(meta, action);
    }

    /// The checkpoint's metadata.
    pub fn meta(&self) -> &CheckpointMeta {
        &self.policy.meta
    }
}

/// A checkpoint acting in several episodes at once: each step, one network
/// call samples the chunks of every episode that needs one. Each episode
/// keeps its own history and noise (its rows of the batch draw from its own
/// generator), so it acts as an [`Actor`] with the same seeds would, up to
/// LibTorch's rounding for a different batch size.
pub struct BatchActor {
    policy: Loaded,
    slots: Vec<Slot>,
}

impl BatchActor {
    /// `slots` episodes at once; slot `i`'s noise is salted with `seed_salts[i]`.
    pub fn new(policy: Loaded, seed_salts: &[u64]) -> BatchActor {
        BatchActor {
            policy,
            slots: seed_salts.iter().map(|&s| Slot::new(s)).collect(),
        }
    }

    /// Start slot `i`'s episode with `seed`.
    pub fn reset(&mut self, i: usize, seed: u64) {
        if let Some(s) = self.slots.get_mut(i) {
            s.reset(seed);
        }
    }

    /// One step for the slots in `active`: `obs[j]` is slot `active[j]`'s
    /// observation (features concatenated), `actions[j]` receives its action.
    pub fn act(&mut self, active: &[usize], obs: &[Vec<f32>], actions: &mut [Vec<f32>]) {
        self.act_seeing(active, obs, &[], actions);
    }

    /// [`BatchActor::act`] for a policy that sees a camera: `frames[j]` is
    /// slot `active[j]`'s image this step (empty for a low-dim policy).
    pub fn act_seeing(
        &mut self,
        active: &[usize],
        obs: &[Vec<f32>],
        frames: &[Frame<'_>],
        actions: &mut [Vec<f32>],
    ) {
        let meta = &self.policy.meta;
        let mut requests: Vec<(usize, Vec<f32>, Vec<u8>, usize)> = Vec::new();
        for (j, (&i, o)) in active.iter().zip(obs).enumerate() {
            let slot = &mut self.slots[i];
            slot.observe(meta, o, frames.get(j).copied());
            if let Some((hist, seen, k)) = slot.request(meta) {
                requests.push((i, hist, seen, k));
            }
        }
        if !requests.is_empty() {
            let rows: Vec<(&[f32], &[u8], usize)> = requests
                .iter()
                .map(|(_, h, s, k)| (h.as_slice(), s.as_slice(), *k))
                .collect();
            // Each requesting slot's generator, in request order (slots ascend).
            let mut wanted = requests.iter().map(|r| (r.0, r.3)).peekable();
            let mut groups = Vec::new();
            for (i, slot) in self.slots.iter_mut().enumerate() {
                if wanted.peek().is_some_and(|w| w.0 == i) {
                    let (_, k) = wanted.next().unwrap_or((i, 1));
                    groups.push((&mut slot.rng, k));
                }
            }
            let sampled = self
                .policy
                .sample_rows_seeing(&rows, &mut PerEpisode(groups));
            for ((i, _, _, _), chunks) in requests.iter().zip(sampled) {
                self.slots[*i].receive(meta, chunks);
            }
        }
        for (&i, a) in active.iter().zip(actions.iter_mut()) {
            self.slots[i].emit(meta, a);
        }
    }

    /// The checkpoint's metadata.
    pub fn meta(&self) -> &CheckpointMeta {
        &self.policy.meta
    }
}

/// The candidate whose actions agree best (least squared difference) with
/// what `prev`, sampled `shift` steps earlier, planned for the same steps:
/// candidate index j is prev's index j + shift. Each chunk is H × `a`.
fn most_coherent(candidates: Vec<Vec<f32>>, prev: &[f32], shift: usize, a: usize) -> Vec<f32> {
    let cost = |c: &[f32]| -> f64 {
        c.iter()
            .zip(prev.iter().skip(shift * a))
            .map(|(x, y)| ((x - y) as f64).powi(2))
            .sum()
    };
    candidates
        .into_iter()
        .map(|c| (cost(&c), c))
        .min_by(|x, y| x.0.total_cmp(&y.0))
        .map(|(_, c)| c)
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::most_coherent;

    #[test]
    fn the_most_coherent_chunk_continues_the_previous_plan() {
        // H = 4, a = 1, shift 2: prev planned 5, 6 for the candidates' steps 0, 1.
        let prev = vec![1.0, 2.0, 5.0, 6.0];
        let switch = vec![-5.0, -6.0, -7.0, -8.0];
        let keep = vec![5.1, 6.2, 7.0, 8.0];
        let near_miss = vec![4.0, 7.0, 7.0, 8.0];
        let got = most_coherent(vec![switch, keep.clone(), near_miss], &prev, 2, 1);
        assert_eq!(got, keep);
    }
}
