//! The I/O benchmark: read and filter-and-write a LeRobot v3.0 dataset, with
//! pyarrow (+ numpy conversion) doing the same work in the same run.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use demo_score_data::{self as data, Dataset, Episode, FeatureSpec, Format, ReadOptions};
use serde::Serialize;

/// The I/O benchmark's synthetic LeRobot v3.0 dataset.
#[derive(Debug, Clone)]
pub struct IoBenchConfig {
    /// Episodes.
    pub episodes: usize,
    /// Frames per episode.
    pub frames: usize,
    /// Width of observation.state.
    pub state_dims: usize,
    /// Width of action.
    pub action_dims: usize,
    /// Seeds the values.
    pub seed: u64,
    /// Run the pyarrow reference too.
    pub with_pyarrow: bool,
}

impl Default for IoBenchConfig {
    fn default() -> Self {
        IoBenchConfig {
            episodes: 1000,
            frames: 400,
            state_dims: 14,
            action_dims: 14,
            seed: 0,
            with_pyarrow: true,
        }
    }
}

/// One timed operation.
#[derive(Debug, Clone, Serialize)]
pub struct Timing {
    /// Wall time.
    pub seconds: f64,
    /// Frames processed per second.
    pub frames_per_s: f64,
}

/// What the I/O benchmark measured.
#[derive(Debug, Clone, Serialize)]
pub struct IoBenchReport {
    /// Episodes.
    pub episodes: usize,
    /// Frames in all.
    pub frames: usize,
    /// Writing the dataset.
    pub write_new: Timing,
    /// Reading it (ours).
    pub read: Timing,
    /// Filtering half the episodes into a new dataset (ours).
    pub filter_write: Timing,
    /// Reading with pyarrow + numpy.
    pub pyarrow_read: Option<Timing>,
    /// Filter-and-write with pyarrow.
    pub pyarrow_filter_write: Option<Timing>,
    /// demo-score read speed / pyarrow read speed
    pub read_ratio: Option<f64>,
    /// pyarrow's filter-and-write time over ours.
    pub filter_write_ratio: Option<f64>,
}

/// A deterministic synthetic dataset (xorshift noise; the values do not matter for I/O).
pub fn synthetic(cfg: &IoBenchConfig) -> Dataset {
    let mut s = cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32 - 0.5
    };
    let mut ds = Dataset::new(
        Format::LeRobot,
        vec![
            FeatureSpec::new(demo_score_data::keys::STATE, cfg.state_dims),
            FeatureSpec::new("action", cfg.action_dims),
        ],
    );
    ds.fps = Some(50.0);
    for e in 0..cfg.episodes {
        let mut ep = Episode {
            source_index: e as i64,
            len: cfg.frames,
            task: Some("benchmark".into()),
            ..Default::default()
        };
        ep.features.insert(
            demo_score_data::keys::STATE.into(),
            (0..cfg.frames * cfg.state_dims).map(|_| next()).collect(),
        );
        ep.features.insert(
            "action".into(),
            (0..cfg.frames * cfg.action_dims).map(|_| next()).collect(),
        );
        ds.episodes.push(ep);
    }
    ds
}

fn timing(seconds: f64, frames: usize) -> Timing {
    Timing {
        seconds,
        frames_per_s: frames as f64 / seconds.max(1e-9),
    }
}

/// Write the dataset under `work`, time ours and pyarrow's; `log` gets progress lines.
pub fn run(
    cfg: &IoBenchConfig,
    work: &Path,
    log: &mut dyn FnMut(&str),
) -> Result<IoBenchReport, Box<dyn std::error::Error>> {
    let ds = synthetic(cfg);
    let frames = ds.num_frames();
    let src = work.join("source");
    let t = Instant::now();
    data::write_new(&ds, Format::LeRobot, &src)?;
    let write_new = timing(t.elapsed().as_secs_f64(), frames);
    log(&format!(
        "wrote {} episodes × {} frames in {:.2} s",
        cfg.episodes, cfg.frames, write_new.seconds
    ));
    drop(ds);

    let t = Instant::now();
    let read_back = data::open(&src, &ReadOptions::default())?;
    let read = timing(t.elapsed().as_secs_f64(), frames);
    log(&format!(
        "read: {:.2} s, {:.0} frames/s",
        read.seconds, read.frames_per_s
    ));

    // Keep every other episode, as a curation would keep part of a dataset.
    let keep: Vec<usize> = (0..read_back.episodes.len()).step_by(2).collect();
    let kept_frames: usize = keep.iter().map(|&i| read_back.episodes[i].len).sum();
    let t = Instant::now();
    data::write_subset(&[(&read_back, &keep)], &work.join("subset"))?;
    let filter_write = timing(t.elapsed().as_secs_f64(), frames);
    log(&format!(
        "filter-and-write ({kept_frames} of {frames} frames kept): {:.2} s, {:.0} input frames/s",
        filter_write.seconds, filter_write.frames_per_s
    ));

    let (mut pyarrow_read, mut pyarrow_filter_write) = (None, None);
    if cfg.with_pyarrow {
        let script = crate::python::tools_dir().join("bench_io_pyarrow.py");
        let out = Command::new(crate::python::interpreter())
            .arg(&script)
            .arg(&src)
            .arg(work.join("subset_pyarrow"))
            .output()
            .map_err(|e| format!("running {}: {e}", script.display()))?;
        if !out.status.success() {
            return Err(format!(
                "pyarrow reference failed: {}",
                String::from_utf8_lossy(&out.stderr)
            )
            .into());
        }
        let v: serde_json::Value = serde_json::from_slice(&out.stdout)?;
        let secs = |k: &str| {
            v.get(k)
                .and_then(|x| x.as_f64())
                .ok_or_else(|| format!("pyarrow reference printed no {k}"))
        };
        pyarrow_read = Some(timing(secs("read_s")?, frames));
        pyarrow_filter_write = Some(timing(secs("filter_write_s")?, frames));
    }
    let ratio = |ours: &Timing, theirs: &Option<Timing>| {
        theirs.as_ref().map(|t| ours.frames_per_s / t.frames_per_s)
    };
    Ok(IoBenchReport {
        episodes: cfg.episodes,
        frames,
        read_ratio: ratio(&read, &pyarrow_read),
        filter_write_ratio: ratio(&filter_write, &pyarrow_filter_write),
        write_new,
        read,
        filter_write,
        pyarrow_read,
        pyarrow_filter_write,
    })
}

/// The report as a table.
pub fn format_report(r: &IoBenchReport) -> String {
    let mut s = format!(
        "LeRobot v3.0 I/O, {} episodes, {} frames\n",
        r.episodes, r.frames
    );
    s += &format!("{:<28} {:>10} {:>14}\n", "stage", "seconds", "frames/s");
    let mut row = |name: &str, t: &Timing| {
        s += &format!("{name:<28} {:>10.3} {:>14.0}\n", t.seconds, t.frames_per_s)
    };
    row("demo-score write (new)", &r.write_new);
    row("demo-score read", &r.read);
    row("demo-score filter+write", &r.filter_write);
    if let Some(t) = &r.pyarrow_read {
        row("pyarrow read + numpy", t);
    }
    if let Some(t) = &r.pyarrow_filter_write {
        row("pyarrow filter+write", t);
    }
    if let Some(x) = r.read_ratio {
        s += &format!("read speed vs pyarrow: {x:.2}x\n");
    }
    if let Some(x) = r.filter_write_ratio {
        s += &format!("filter+write speed vs pyarrow: {x:.2}x\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiny_io_bench_runs_and_times_every_stage() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = IoBenchConfig {
            episodes: 4,
            frames: 10,
            with_pyarrow: false,
            ..Default::default()
        };
        let r = run(&cfg, dir.path(), &mut |_| {}).unwrap();
        assert_eq!(r.frames, 40);
        assert!(r.read.frames_per_s > 0.0 && r.filter_write.frames_per_s > 0.0);
        let sub = data::open(&dir.path().join("subset"), &ReadOptions::default()).unwrap();
        assert_eq!(sub.episodes.len(), 2);
    }
}
