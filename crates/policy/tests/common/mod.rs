//! Toy datasets shared by the policy tests.

use std::collections::BTreeMap;

use demo_score_data::{Dataset, Episode, FeatureSpec, Format};

/// Episodes with the same observations (a phase and its complement) whose
/// actions hold one value per episode, `mode(e)` (± small noise), in both dims.
/// Episodes with an odd index are labelled failures.
pub fn bimodal(episodes: usize, len: usize, mode: impl Fn(usize) -> f32) -> Dataset {
    let mut ds = Dataset::new(
        Format::LeRobot,
        vec![
            FeatureSpec::new("observation.state", 2),
            FeatureSpec::new("action", 2),
        ],
    );
    let mut rng = demo_score_policy::rng::seeded(11);
    for e in 0..episodes {
        let m = mode(e);
        let mut obs = Vec::new();
        let mut act = Vec::new();
        for t in 0..len {
            // The same observations in every episode: only the mode differs.
            let phase = t as f32 / len as f32;
            obs.extend([phase, 1.0 - phase]);
            act.extend([m + 0.03 * rng.normal(), m + 0.03 * rng.normal()]);
        }
        ds.episodes.push(Episode {
            source_index: e as i64,
            len,
            features: BTreeMap::from([
                ("observation.state".to_string(), obs),
                ("action".to_string(), act),
            ]),
            success: Some(if e % 2 == 0 { 1.0 } else { 0.0 }),
            ..Default::default()
        });
    }
    ds
}
