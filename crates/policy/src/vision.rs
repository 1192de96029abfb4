//! What a policy sees of a camera: frames as tensors, the convolutional
//! trunk, and the two ways the policies read its feature map — Diffusion
//! Policy's spatial softmax (a few expected keypoint coordinates per frame,
//! concatenated with the observation features) and ACT's image tokens (each
//! cell of the feature map one encoder token, with a 2-D sinusoidal position).
//!
//! Frames travel as RGB bytes, height × width × 3, rows top to bottom (the
//! data crate's `FrameSource` layout), resized once to the config's
//! `image_size`; cropping (random in training, the centre when acting) and
//! normalisation (per-channel mean and standard deviation of the training
//! frames, LeRobot's `MEAN_STD` for images) happen per batch.

use serde::{Deserialize, Serialize};
use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use crate::config::{Backbone, VisionConfig};
use crate::rng::Rng;

/// Per-channel statistics of the training frames, in [0, 1] units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageNorm {
    /// Mean of R, G, B.
    pub mean: [f32; 3],
    /// Standard deviation of R, G, B (at least 1/255: a flat channel stays finite).
    pub std: [f32; 3],
}

impl ImageNorm {
    /// Fitted on every pixel of `frames` (each a whole number of RGB pixels).
    pub fn fit<'a>(frames: impl IntoIterator<Item = &'a [u8]>) -> ImageNorm {
        let mut sum = [0f64; 3];
        let mut sq = [0f64; 3];
        let mut n = 0f64;
        for f in frames {
            for px in f.chunks_exact(3) {
                for c in 0..3 {
                    let v = px[c] as f64 / 255.0;
                    sum[c] += v;
                    sq[c] += v * v;
                }
                n += 1.0;
            }
        }
        let n = n.max(1.0);
        let mut mean = [0f32; 3];
        let mut std = [0f32; 3];
        for c in 0..3 {
            let m = sum[c] / n;
            mean[c] = m as f32;
            std[c] = (sq[c] / n - m * m).max(0.0).sqrt().max(1.0 / 255.0) as f32;
        }
        ImageNorm { mean, std }
    }
}

/// Resize an RGB frame by area averaging (each output pixel the mean of the
/// source pixels its footprint covers, fractionally at the edges): what a
/// 480×640 camera frame needs to become a 48×64 one without aliasing.
pub fn resize(src: &[u8], (sh, sw): (usize, usize), (dh, dw): (usize, usize)) -> Vec<u8> {
    if (sh, sw) == (dh, dw) {
        return src.to_vec();
    }
    // Per axis: for each output index, the (source index, weight) it covers.
    let spans = |s: usize, d: usize| -> Vec<Vec<(usize, f32)>> {
        let scale = s as f64 / d as f64;
        (0..d)
            .map(|o| {
                let (lo, hi) = (o as f64 * scale, (o + 1) as f64 * scale);
                if scale <= 1.0 {
                    // Upsampling: the nearest source pixel.
                    let i = (((lo + hi) / 2.0) as usize).min(s - 1);
                    return vec![(i, 1.0)];
                }
                let mut v = Vec::new();
                let mut i = lo.floor() as usize;
                while (i as f64) < hi && i < s {
                    let w = (hi.min(i as f64 + 1.0) - lo.max(i as f64)) / scale;
                    if w > 0.0 {
                        v.push((i, w as f32));
                    }
                    i += 1;
                }
                v
            })
            .collect()
    };
    let (rows, cols) = (spans(sh, dh), spans(sw, dw));
    let mut out = Vec::with_capacity(dh * dw * 3);
    for r in &rows {
        for c in &cols {
            let mut acc = [0f32; 3];
            for &(y, wy) in r {
                for &(x, wx) in c {
                    let p = (y * sw + x) * 3;
                    for (k, a) in acc.iter_mut().enumerate() {
                        *a += wy * wx * src[p + k] as f32;
                    }
                }
            }
            out.extend(acc.iter().map(|a| a.round().clamp(0.0, 255.0) as u8));
        }
    }
    out
}

/// Copy the (ch, cw) window at (top, left) of an (h, w) RGB frame onto `out`.
pub fn crop_into(
    frame: &[u8],
    width: usize,
    (top, left): (usize, usize),
    (ch, cw): (usize, usize),
    out: &mut Vec<u8>,
) {
    for r in top..top + ch {
        let start = (r * width + left) * 3;
        out.extend_from_slice(&frame[start..start + cw * 3]);
    }
}

/// Where the crop of a frame starts: uniformly at random in training
/// (Diffusion Policy's `RandomCrop`), the centre otherwise.
pub fn crop_origin(cfg: &VisionConfig, rng: Option<&mut Rng>) -> (usize, usize) {
    let [h, w] = cfg.image_size;
    let [ch, cw] = cfg.crop_size;
    match rng {
        Some(r) => (r.below(h - ch + 1), r.below(w - cw + 1)),
        None => ((h - ch) / 2, (w - cw) / 2),
    }
}

/// Cropped frames (n of them, concatenated HWC bytes) as the network's
/// input: (n, 3, ch, cw) floats, normalised.
pub fn to_input(
    crops: &[u8],
    n: usize,
    cfg: &VisionConfig,
    norm: &ImageNorm,
    device: Device,
) -> Tensor {
    let [ch, cw] = cfg.crop_size;
    let x = Tensor::from_slice(crops)
        .view([n as i64, ch as i64, cw as i64, 3])
        .to_device(device)
        .permute([0, 3, 1, 2])
        .to_kind(Kind::Float)
        / 255.0;
    let mean = Tensor::from_slice(&norm.mean)
        .view([1, 3, 1, 1])
        .to_device(device);
    let std = Tensor::from_slice(&norm.std)
        .view([1, 3, 1, 1])
        .to_device(device);
    (x - mean) / std
}

fn conv(p: nn::Path, i: i64, o: i64, k: i64, stride: i64) -> nn::Conv2D {
    nn::conv2d(
        p,
        i,
        o,
        k,
        nn::ConvConfig {
            stride,
            padding: k / 2,
            bias: false,
            ..Default::default()
        },
    )
}

fn group_norm(p: nn::Path, groups: i64, channels: i64) -> nn::GroupNorm {
    nn::group_norm(p, groups.min(channels), channels, Default::default())
}

#[derive(Debug)]
struct BasicBlock {
    conv1: nn::Conv2D,
    bn1: nn::GroupNorm,
    conv2: nn::Conv2D,
    bn2: nn::GroupNorm,
    downsample: Option<(nn::Conv2D, nn::GroupNorm)>,
}

impl BasicBlock {
    fn new(p: &nn::Path, i: i64, o: i64, stride: i64, groups: i64) -> BasicBlock {
        BasicBlock {
            conv1: conv(p / "conv1", i, o, 3, stride),
            bn1: group_norm(p / "bn1", groups, o),
            conv2: conv(p / "conv2", o, o, 3, 1),
            bn2: group_norm(p / "bn2", groups, o),
            downsample: (stride != 1 || i != o).then(|| {
                (
                    conv(p / "downsample" / 0, i, o, 1, stride),
                    group_norm(p / "downsample" / 1, groups, o),
                )
            }),
        }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let h = self.bn1.forward(&self.conv1.forward(x)).relu();
        let h = self.bn2.forward(&self.conv2.forward(&h));
        let skip = match &self.downsample {
            Some((c, n)) => n.forward(&c.forward(x)),
            None => x.shallow_clone(),
        };
        (h + skip).relu()
    }
}

#[derive(Debug)]
enum Trunk {
    Small(Vec<(nn::Conv2D, nn::GroupNorm)>),
    Resnet(Box<Resnet>),
}

#[derive(Debug)]
struct Resnet {
    conv1: nn::Conv2D,
    bn1: nn::GroupNorm,
    layers: Vec<BasicBlock>,
}

/// The convolutional trunk: frames (N, 3, H, W) to a feature map (N, C, h, w).
#[derive(Debug)]
pub struct ImageEncoder {
    trunk: Trunk,
    /// The feature map's (channels, height, width) at the crop size.
    pub map_shape: (i64, i64, i64),
}

impl ImageEncoder {
    /// The trunk under `p` (LeRobot's names: `backbone.conv1`, `backbone.layer1.0.conv1`, …).
    pub fn new(p: &nn::Path, cfg: &VisionConfig) -> ImageEncoder {
        let p = p / "backbone";
        let trunk = match &cfg.backbone {
            Backbone::SmallCnn { channels } => {
                let mut prev = 3;
                let last = channels.len().saturating_sub(1);
                Trunk::Small(
                    channels
                        .iter()
                        .enumerate()
                        .map(|(i, &c)| {
                            let stride = if i == last { 1 } else { 2 };
                            let layer = (
                                conv(&p / "conv" / i, prev, c, 3, stride),
                                group_norm(&p / "norm" / i, cfg.groups, c),
                            );
                            prev = c;
                            layer
                        })
                        .collect(),
                )
            }
            Backbone::Resnet18 => {
                let mut layers = Vec::new();
                let mut prev = 64;
                for (l, &c) in [64i64, 128, 256, 512].iter().enumerate() {
                    for b in 0..2 {
                        let stride = if b == 0 && l > 0 { 2 } else { 1 };
                        let path = &p / format!("layer{}", l + 1) / b;
                        layers.push(BasicBlock::new(&path, prev, c, stride, cfg.groups));
                        prev = c;
                    }
                }
                Trunk::Resnet(Box::new(Resnet {
                    conv1: conv(&p / "conv1", 3, 64, 7, 2),
                    bn1: group_norm(&p / "bn1", cfg.groups, 64),
                    layers,
                }))
            }
        };
        let mut enc = ImageEncoder {
            trunk,
            map_shape: (0, 0, 0),
        };
        let [ch, cw] = cfg.crop_size;
        let probe = tch::no_grad(|| {
            enc.forward(&Tensor::zeros(
                [1, 3, ch as i64, cw as i64],
                (Kind::Float, p.device()),
            ))
        });
        let s = probe.size();
        enc.map_shape = (s[1], s[2], s[3]);
        enc
    }

    /// The feature map of normalised frames (N, 3, H, W).
    pub fn forward(&self, x: &Tensor) -> Tensor {
        match &self.trunk {
            Trunk::Small(layers) => {
                let mut h = x.shallow_clone();
                for (c, n) in layers {
                    h = n.forward(&c.forward(&h)).relu();
                }
                h
            }
            Trunk::Resnet(r) => {
                let Resnet { conv1, bn1, layers } = r.as_ref();
                let mut h = bn1.forward(&conv1.forward(x)).relu().max_pool2d(
                    [3, 3],
                    [2, 2],
                    [1, 1],
                    [1, 1],
                    false,
                );
                for b in layers {
                    h = b.forward(&h);
                }
                h
            }
        }
    }
}

/// Diffusion Policy's image feature: a 1×1 convolution to K keypoint maps,
/// a softmax over each map's cells, the expected (x, y) of each in [−1, 1],
/// then a linear layer and ReLU over the 2K coordinates.
#[derive(Debug)]
pub struct SpatialSoftmax {
    keypoints: nn::Conv2D,
    out: nn::Linear,
    grid: Tensor,
    k: i64,
}

impl SpatialSoftmax {
    /// Under `p` (`pool.nets`, `out`), for feature maps of `map_shape`.
    pub fn new(p: &nn::Path, map_shape: (i64, i64, i64), k: i64) -> SpatialSoftmax {
        let (c, h, w) = map_shape;
        let lin = |n: i64| -> Vec<f32> {
            (0..n)
                .map(|i| {
                    if n == 1 {
                        0.0
                    } else {
                        -1.0 + 2.0 * i as f32 / (n - 1) as f32
                    }
                })
                .collect()
        };
        let (xs, ys) = (lin(w), lin(h));
        let mut grid = Vec::with_capacity((2 * h * w) as usize);
        for y in &ys {
            for x in &xs {
                grid.push(*x);
                grid.push(*y);
            }
        }
        SpatialSoftmax {
            keypoints: nn::conv2d(p / "pool" / "nets", c, k, 1, Default::default()),
            out: nn::linear(p / "out", 2 * k, 2 * k, Default::default()),
            grid: Tensor::from_slice(&grid)
                .view([h * w, 2])
                .to_device(p.device()),
            k,
        }
    }

    /// Image features (N, 2K) of feature maps (N, C, h, w).
    pub fn forward(&self, map: &Tensor) -> Tensor {
        let n = map.size()[0];
        let logits = self.keypoints.forward(map).flatten(2, 3); // (N, K, h·w)
        let attention = logits.softmax(-1, Kind::Float);
        let coords = attention.matmul(&self.grid); // (N, K, 2)
        self.out.forward(&coords.view([n, 2 * self.k])).relu()
    }

    /// The feature width, 2K.
    pub fn dims(&self) -> i64 {
        2 * self.k
    }
}

/// DETR's (and ACT's) fixed 2-D sinusoidal position of each feature-map
/// cell: half the width encodes the row, half the column. (h·w, d).
pub fn sinusoidal_2d(h: i64, w: i64, d: i64) -> Vec<f32> {
    let half = d / 2;
    let mut out = Vec::with_capacity((h * w * d) as usize);
    let enc = |pos: f64, j: i64, out: &mut Vec<f32>| {
        let angle = pos / 10000f64.powf(2.0 * (j / 2) as f64 / half as f64);
        out.push(if j % 2 == 0 { angle.sin() } else { angle.cos() } as f32);
    };
    for y in 0..h {
        for x in 0..w {
            for j in 0..half {
                enc((y + 1) as f64, j, &mut out);
            }
            for j in 0..d - half {
                enc((x + 1) as f64, j, &mut out);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn area_resize_averages_blocks_and_keeps_flat_images() {
        // A 4×4 frame of four 2×2 blocks becomes their four means.
        let mut src = vec![0u8; 4 * 4 * 3];
        for y in 0..4 {
            for x in 0..4 {
                let v = match (y / 2, x / 2) {
                    (0, 0) => 10,
                    (0, 1) => 20,
                    (1, 0) => 30,
                    _ => 40,
                };
                let v = v + ((y + x) % 2) as u8 * 2; // means 11, 21, 31, 41
                src[(y * 4 + x) * 3..(y * 4 + x) * 3 + 3].fill(v);
            }
        }
        let out = resize(&src, (4, 4), (2, 2));
        assert_eq!(
            out.chunks(3).map(|p| p[0]).collect::<Vec<_>>(),
            [11, 21, 31, 41]
        );
        let flat = vec![77u8; 30 * 40 * 3];
        assert!(resize(&flat, (30, 40), (7, 9)).iter().all(|&v| v == 77));
    }

    #[test]
    fn crops_are_centred_when_acting_and_inside_when_training() {
        let cfg = VisionConfig::cpu("top");
        assert_eq!(crop_origin(&cfg, None), (2, 3));
        let mut rng = crate::rng::seeded(1);
        let mut seen = std::collections::HashSet::new();
        for _ in 0..200 {
            let (t, l) = crop_origin(&cfg, Some(&mut rng));
            assert!(t <= 4 && l <= 6);
            seen.insert((t, l));
        }
        assert!(seen.len() > 10, "random crops vary: {seen:?}");
        let frame: Vec<u8> = (0..48 * 64 * 3).map(|i| (i % 251) as u8).collect();
        let mut out = Vec::new();
        crop_into(&frame, 64, (2, 3), (44, 58), &mut out);
        assert_eq!(out.len(), 44 * 58 * 3);
        assert_eq!(out[0], frame[(2 * 64 + 3) * 3]);
    }

    #[test]
    fn encoders_give_the_feature_maps_and_keypoints_they_say() {
        let vs = nn::VarStore::new(Device::Cpu);
        let cfg = VisionConfig::cpu("top");
        let enc = ImageEncoder::new(&vs.root(), &cfg);
        assert_eq!(enc.map_shape, (64, 11, 15));
        let pool = SpatialSoftmax::new(&vs.root(), enc.map_shape, cfg.keypoints);
        let x = Tensor::randn([5, 3, 44, 58], (Kind::Float, Device::Cpu));
        let f = pool.forward(&enc.forward(&x));
        assert_eq!(f.size(), vec![5, 64]);
        let names = vs.variables();
        assert!(names.contains_key("backbone.conv.0.weight"));
        assert!(names.contains_key("pool.nets.weight"));
        let vs = nn::VarStore::new(Device::Cpu);
        let cfg = VisionConfig {
            crop_size: [64, 96],
            image_size: [64, 96],
            ..VisionConfig::paper("top")
        };
        let enc = ImageEncoder::new(&vs.root(), &cfg);
        assert_eq!(enc.map_shape, (512, 2, 3));
        let names = vs.variables();
        for n in [
            "backbone.conv1.weight",
            "backbone.layer1.0.conv1.weight",
            "backbone.layer2.0.downsample.0.weight",
            "backbone.layer4.1.bn2.weight",
        ] {
            assert!(names.contains_key(n), "missing {n}");
        }
        let params: i64 = vs
            .trainable_variables()
            .iter()
            .map(|t| t.numel() as i64)
            .sum();
        // ResNet-18 without its classifier: 11.18 M parameters.
        assert!((11_100_000..11_250_000).contains(&params), "{params}");
    }

    #[test]
    fn image_norm_fits_channel_statistics() {
        let frame: Vec<u8> = [0u8, 255, 100].repeat(10);
        let n = ImageNorm::fit([frame.as_slice()]);
        assert!((n.mean[1] - 1.0).abs() < 1e-6 && (n.mean[2] - 100.0 / 255.0).abs() < 1e-6);
        assert!(
            (n.std[0] - 1.0 / 255.0).abs() < 1e-7,
            "flat channels stay finite"
        );
    }
}
