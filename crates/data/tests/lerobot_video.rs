//! LeRobot camera datasets: frames rendered while writing are encoded as
//! LeRobot encodes them, and decode back within codec tolerance.
//! Needs ffmpeg with libsvtav1 (CI installs Debian's and sets
//! DEMO_SCORE_REQUIRE_FFMPEG=1; elsewhere the test is skipped without one).

use std::path::{Path, PathBuf};
use std::process::Command;

use demo_score_data::{self as data, Dataset, Episode, FeatureSpec, Format, FrameSource};

const H: usize = 64;
const W: usize = 96;

fn ffmpeg() -> Option<PathBuf> {
    let found = data::lerobot::video_write::find_ffmpeg();
    assert!(
        found.is_some() || std::env::var_os("DEMO_SCORE_REQUIRE_FFMPEG").is_none(),
        "DEMO_SCORE_REQUIRE_FFMPEG is set but no ffmpeg was found"
    );
    if found.is_none() {
        eprintln!("no ffmpeg: skipping");
    }
    found
}

/// Smooth frames that differ by camera, episode and time.
struct Gradients;

fn pixel(cam: usize, ep: usize, t: usize, y: usize, x: usize) -> [u8; 3] {
    [
        (40 + x + 12 * t) as u8,
        (30 + 2 * y + 60 * cam) as u8,
        (50 + 40 * ep) as u8,
    ]
}

impl FrameSource for Gradients {
    fn cameras(&self) -> Vec<String> {
        vec!["top".into(), "angle".into()]
    }
    fn frame_shape(&self) -> (usize, usize) {
        (H, W)
    }
    fn render(&mut self, ep: &Episode, out: &mut [Vec<u8>]) -> Result<(), String> {
        for (cam, buf) in out.iter_mut().enumerate() {
            buf.clear();
            for t in 0..ep.len {
                for y in 0..H {
                    for x in 0..W {
                        buf.extend_from_slice(&pixel(cam, ep.source_index as usize, t, y, x));
                    }
                }
            }
        }
        Ok(())
    }
}

fn dataset(lens: &[usize]) -> Dataset {
    let mut ds = Dataset::new(
        Format::LeRobot,
        vec![
            FeatureSpec::new(data::keys::STATE, 2),
            FeatureSpec::new(data::keys::ACTION, 2),
        ],
    );
    ds.fps = Some(50.0);
    for (i, &len) in lens.iter().enumerate() {
        let mut ep = Episode {
            source_index: i as i64,
            len,
            ..Default::default()
        };
        ep.features
            .insert(data::keys::STATE.into(), vec![i as f32; len * 2]);
        ep.features
            .insert(data::keys::ACTION.into(), vec![0.5; len * 2]);
        ds.episodes.push(ep);
    }
    ds
}

/// Every frame of `file`, decoded by ffmpeg to RGB.
fn decode(ffmpeg: &Path, file: &Path) -> Vec<u8> {
    let o = Command::new(ffmpeg)
        .args(["-v", "error", "-i"])
        .arg(file)
        .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    o.stdout
}

#[test]
fn camera_frames_become_lerobot_videos_that_decode_to_what_was_rendered() {
    let Some(ffmpeg) = ffmpeg() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cams");
    let lens = [7, 5, 9];
    let ds = dataset(&lens);
    data::write_new_with_frames(&ds, Format::LeRobot, &out, &mut Gradients).unwrap();

    // The numeric data reads back as before; the clips are where the frames are.
    let back = data::open(&out, &Default::default()).unwrap();
    assert_eq!(back.episodes.len(), 3);
    let clips = data::lerobot::video::video_clips(&out).unwrap();
    let mut start = 0usize;
    for (e, &len) in lens.iter().enumerate() {
        let c = &clips[&(e as i64)];
        assert_eq!(c.len(), 2);
        for clip in c {
            assert!(
                (clip.from_timestamp - start as f64 / 50.0).abs() < 1e-9,
                "{clip:?}"
            );
        }
        start += len;
    }

    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/info.json")).unwrap())
            .unwrap();
    let top = &info["features"]["observation.images.top"];
    assert_eq!(top["dtype"], "video");
    assert_eq!(top["shape"], serde_json::json!([H, W, 3]));
    assert_eq!(top["info"]["video.codec"], "av1");
    assert_eq!(top["info"]["video.pix_fmt"], "yuv420p");
    assert_eq!(top["info"]["video.fps"], 50);
    assert!(info["video_path"].is_string());

    // Decoded frames equal the rendered ones within codec tolerance.
    for (cam, key) in ["observation.images.top", "observation.images.angle"]
        .iter()
        .enumerate()
    {
        let file = out.join(format!("videos/{key}/chunk-000/file-000.mp4"));
        let pixels = decode(&ffmpeg, &file);
        let total: usize = lens.iter().sum();
        assert_eq!(
            pixels.len(),
            total * H * W * 3,
            "{key}: every frame, in order"
        );
        let (mut err, mut n, mut t0) = (0f64, 0usize, 0usize);
        for (e, &len) in lens.iter().enumerate() {
            for t in 0..len {
                for y in 0..H {
                    for x in 0..W {
                        let want = pixel(cam, e, t, y, x);
                        let at = (((t0 + t) * H + y) * W + x) * 3;
                        for c in 0..3 {
                            err += (pixels[at + c] as f64 - want[c] as f64).abs();
                            n += 1;
                        }
                    }
                }
            }
            t0 += len;
        }
        let mean = err / n as f64;
        eprintln!("{key}: mean absolute error {mean:.2} levels");
        assert!(mean < 3.0, "{key}: mean absolute error {mean:.2} levels");
    }

    // Per-channel statistics of what was rendered, in [0, 1].
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/stats.json")).unwrap())
            .unwrap();
    let s = &stats["observation.images.top"];
    let blue = |ep: usize| (50 + 40 * ep) as f64 / 255.0;
    assert!((s["min"][2][0][0].as_f64().unwrap() - blue(0)).abs() < 1e-9);
    assert!((s["max"][2][0][0].as_f64().unwrap() - blue(2)).abs() < 1e-9);
    assert_eq!(s["count"], serde_json::json!([lens.iter().sum::<usize>()]));
    let mean_blue = (7.0 * blue(0) + 5.0 * blue(1) + 9.0 * blue(2)) / 21.0;
    assert!((s["mean"][2][0][0].as_f64().unwrap() - mean_blue).abs() < 1e-9);
    assert!(stats["observation.state"].is_object());
}

#[test]
fn frames_too_small_for_the_encoder_are_refused_naming_the_limit() {
    struct Tiny;
    impl FrameSource for Tiny {
        fn cameras(&self) -> Vec<String> {
            vec!["top".into()]
        }
        fn frame_shape(&self) -> (usize, usize) {
            (16, 24)
        }
        fn render(&mut self, _: &Episode, _: &mut [Vec<u8>]) -> Result<(), String> {
            Ok(())
        }
    }
    if ffmpeg().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tiny");
    let e = data::write_new_with_frames(&dataset(&[3]), Format::LeRobot, &out, &mut Tiny)
        .unwrap_err()
        .to_string();
    assert!(e.contains("at least 64×64"), "{e}");
    assert!(!out.exists(), "nothing is left behind");
}

/// robomimic keeps images raw: `obs/<camera>_image` is every rendered frame
/// exactly, `next_obs/<camera>_image` the next one (the last repeated).
#[test]
fn camera_frames_become_robomimic_image_observations() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cams.hdf5");
    let lens = [4, 6];
    let mut ds = dataset(&lens);
    // robomimic's own names (what `collect::for_format` gives the writer).
    ds.format = Format::Robomimic;
    for spec in &mut ds.features {
        spec.key = data::keys::from_lerobot(&spec.key, Format::Robomimic);
    }
    for ep in &mut ds.episodes {
        ep.features = std::mem::take(&mut ep.features)
            .into_iter()
            .map(|(k, v)| (data::keys::from_lerobot(&k, Format::Robomimic), v))
            .collect();
    }
    data::write_new_with_frames(&ds, Format::Robomimic, &out, &mut Gradients).unwrap();
    let back = data::open(&out, &Default::default()).unwrap();
    assert_eq!(back.episodes.len(), 2, "the numeric data reads back");
    let f = hdf5::File::open(&out).unwrap();
    for (e, &len) in lens.iter().enumerate() {
        for (cam, name) in ["top_image", "angle_image"].iter().enumerate() {
            let obs = f.dataset(&format!("data/demo_{e}/obs/{name}")).unwrap();
            assert_eq!(obs.shape(), vec![len, H, W, 3]);
            let px: Vec<u8> = obs.read_raw().unwrap();
            let next: Vec<u8> = f
                .dataset(&format!("data/demo_{e}/next_obs/{name}"))
                .unwrap()
                .read_raw()
                .unwrap();
            for t in 0..len {
                let (y, x) = (H / 2, W / 3);
                let at = ((t * H + y) * W + x) * 3;
                assert_eq!(px[at..at + 3], pixel(cam, e, t, y, x), "{name} frame {t}");
                let n = (t + 1).min(len - 1);
                assert_eq!(next[at..at + 3], pixel(cam, e, n, y, x), "next {name} {t}");
            }
        }
    }
}

/// `dataset` renamed as `format` names its features.
fn dataset_as(lens: &[usize], format: Format) -> Dataset {
    let mut ds = dataset(lens);
    ds.format = format;
    for spec in &mut ds.features {
        spec.key = data::keys::from_lerobot(&spec.key, format);
    }
    for ep in &mut ds.episodes {
        ep.features = std::mem::take(&mut ep.features)
            .into_iter()
            .map(|(k, v)| (data::keys::from_lerobot(&k, format), v))
            .collect();
    }
    ds
}

/// Every camera's frames of `ds`'s episodes, as `Gradients` renders them.
fn rendered(ds: &Dataset) -> Vec<Vec<Vec<u8>>> {
    ds.episodes
        .iter()
        .map(|ep| {
            let mut out = vec![Vec::new(); 2];
            Gradients.render(ep, &mut out).unwrap();
            out
        })
        .collect()
}

/// What a dataset stores reads back as a frame source: exactly from HDF5,
/// within codec tolerance from LeRobot's videos (each episode's clip found by
/// its timestamp in the shared file), episode by episode.
#[test]
fn stored_frames_read_back_what_each_format_wrote() {
    let dir = tempfile::tempdir().unwrap();
    let lens = [7, 5, 9];
    let cams = vec!["top".to_string(), "angle".to_string()];
    let mut formats = vec![
        (Format::Aloha, dir.path().join("aloha")),
        (Format::Robomimic, dir.path().join("cams.hdf5")),
    ];
    if ffmpeg().is_some() {
        formats.push((Format::LeRobot, dir.path().join("lerobot")));
    }
    for (format, out) in formats {
        let ds = dataset_as(&lens, format);
        data::write_new_with_frames(&ds, format, &out, &mut Gradients).unwrap();
        let back = data::open(&out, &Default::default()).unwrap();
        let mut stored = data::stored_frames::StoredFrames::open(&out, &cams).unwrap();
        assert_eq!(stored.frame_shape(), (H, W), "{format}");
        let want = rendered(&ds);
        for (e, ep) in back.episodes.iter().enumerate() {
            let mut got = vec![Vec::new(); 2];
            stored.render(ep, &mut got).unwrap();
            for c in 0..2 {
                assert_eq!(got[c].len(), want[e][c].len(), "{format} episode {e}");
                let err: f64 = got[c]
                    .iter()
                    .zip(&want[e][c])
                    .map(|(a, b)| (*a as f64 - *b as f64).abs())
                    .sum::<f64>()
                    / got[c].len() as f64;
                match format {
                    Format::LeRobot => assert!(err < 3.0, "episode {e} camera {c}: {err}"),
                    _ => assert_eq!(err, 0.0, "{format} episode {e} camera {c}"),
                }
            }
        }
        let e = data::stored_frames::StoredFrames::open(&out, &["wrist".to_string()])
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("wrist"), "{format}: {e}");
    }
}
