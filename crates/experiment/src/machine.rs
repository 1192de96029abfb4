//! The machine a run trained on, as `run.json` records it.
//!
//! Why: LibTorch's CPU kernels (ATen's vectorized ones, oneDNN, MKL) choose
//! their code path by instruction set, and float results differ between
//! paths. Over thousands of training steps the difference grows into a
//! different policy: the same seed retrained on another machine is another
//! draw (docs/experiments.md, 2026-12-22). A record that names the CPU, the
//! instruction sets the kernels dispatch on and the variables that pin them
//! says when two runs can be expected to agree.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The environment variables that pin LibTorch's CPU code paths (and the
/// thread count, which changes reduction order).
pub const KERNEL_ENV: [&str; 5] = [
    "ATEN_CPU_CAPABILITY",
    "MKL_CBWR",
    "ONEDNN_MAX_CPU_ISA",
    "DNNL_MAX_CPU_ISA",
    "OMP_NUM_THREADS",
];

/// Opt-out of [`kernel_pins`]: set (to anything) to let LibTorch pick its
/// CPU's fastest code paths, at the cost of results that differ by machine.
pub const NATIVE_KERNELS_ENV: &str = "DEMO_SCORE_NATIVE_KERNELS";

/// The pins that make LibTorch compute as on any x86-64 CPU with AVX2 and
/// FMA: ATen's vectorized kernels at `avx2`, MKL's conditional numerical
/// reproducibility branch at `AVX2`, oneDNN at most `AVX2`.
///
/// Why these: on an AVX2 machine (the 2-core machines the evidence ran on)
/// each equals the path LibTorch picks by itself, bit for bit
/// (docs/experiments.md, "does LibTorch's CPU code path change a policy?"),
/// so pinning changes nothing there; an AVX-512 machine would otherwise take
/// other paths, whose rounding turns the same seed into another policy.
/// Returned only for what is not set already (a user's own pin wins), on
/// x86-64 CPUs that have AVX2 and FMA (elsewhere the pins would not exist or
/// would select instructions the CPU lacks), and not at all when
/// [`NATIVE_KERNELS_ENV`] is set. They must be in the environment before
/// LibTorch starts: the CLI restarts itself with them.
pub fn kernel_pins(
    machine: &Machine,
    is_set: impl Fn(&str) -> bool,
) -> Vec<(&'static str, &'static str)> {
    const PINS: [(&str, &str); 3] = [
        ("ATEN_CPU_CAPABILITY", "avx2"),
        ("MKL_CBWR", "AVX2"),
        ("ONEDNN_MAX_CPU_ISA", "AVX2"),
    ];
    let has = |f: &str| machine.isa.iter().any(|i| i == f);
    if is_set(NATIVE_KERNELS_ENV) || machine.arch != "x86_64" || !has("avx2") || !has("fma") {
        return vec![];
    }
    PINS.into_iter().filter(|(k, _)| !is_set(k)).collect()
}

/// The instruction-set extensions the kernels dispatch on, as
/// `/proc/cpuinfo` names them (x86 `flags`, Arm `Features`).
const DISPATCH_FLAGS: [&str; 14] = [
    "sse4_2",
    "avx",
    "avx2",
    "fma",
    "f16c",
    "avx512f",
    "avx512bw",
    "avx512vl",
    "avx512_vnni",
    "avx512_bf16",
    "amx_tile",
    "amx_bf16",
    "asimd",
    "sve",
];

/// What `run.json` records of the machine.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Machine {
    /// CPU architecture (`x86_64`, `aarch64`).
    pub arch: String,
    /// CPU model name; "unknown" where the OS does not say.
    pub cpu: String,
    /// The dispatch-relevant extensions this CPU has, in a fixed order.
    pub isa: Vec<String>,
    /// Logical CPUs this process may use.
    pub logical_cpus: usize,
    /// Those of [`KERNEL_ENV`] that were set, with their values.
    pub kernel_env: BTreeMap<String, String>,
}

impl Machine {
    /// This machine, now.
    pub fn this() -> Self {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let kernel_env = KERNEL_ENV
            .iter()
            .filter_map(|k| std::env::var(k).ok().map(|v| (k.to_string(), v)))
            .collect();
        Self::from_cpuinfo(&cpuinfo, kernel_env)
    }

    /// Parsed from the text of `/proc/cpuinfo` (the first processor's
    /// entries: the CPUs of one machine agree).
    pub fn from_cpuinfo(cpuinfo: &str, kernel_env: BTreeMap<String, String>) -> Self {
        let field = |names: &[&str]| {
            cpuinfo.lines().find_map(|line| {
                let (key, value) = line.split_once(':')?;
                names
                    .contains(&key.trim())
                    .then(|| value.trim().to_string())
            })
        };
        let cpu = field(&["model name", "Model", "CPU part"]).unwrap_or_else(|| "unknown".into());
        let flags = field(&["flags", "Features"]).unwrap_or_default();
        let have: Vec<&str> = flags.split_whitespace().collect();
        let isa = DISPATCH_FLAGS
            .iter()
            .filter(|f| have.contains(f))
            .map(|f| f.to_string())
            .collect();
        Self {
            arch: std::env::consts::ARCH.into(),
            cpu,
            isa,
            logical_cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
            kernel_env,
        }
    }

    /// Whether trained stages can be expected to reproduce between the two:
    /// the same instruction sets and the same pins (the model name alone
    /// may differ between steppings that compute alike).
    pub fn same_kernels(&self, other: &Machine) -> bool {
        self.arch == other.arch && self.isa == other.isa && self.kernel_env == other.kernel_env
    }

    /// One line for logs and warnings.
    pub fn describe(&self) -> String {
        let pins = if self.kernel_env.is_empty() {
            "no kernel pins".to_string()
        } else {
            self.kernel_env
                .iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        format!(
            "{} ({}; {}; {} CPUs; {pins})",
            self.cpu,
            self.arch,
            self.isa.join(" "),
            self.logical_cpus
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPYC: &str = "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC\n\
        flags\t\t: fpu sse sse2 sse4_1 sse4_2 avx avx2 fma f16c\n\nprocessor\t: 1\n\
        model name\t: AMD EPYC\nflags\t\t: fpu sse sse2 sse4_1 sse4_2 avx avx2 fma f16c\n";
    const XEON: &str = "processor\t: 0\nmodel name\t: Intel(R) Xeon(R) Platinum 8481C\n\
        flags\t\t: sse4_2 avx avx2 fma f16c avx512f avx512bw avx512vl avx512_vnni avx512_bf16 amx_bf16 amx_tile\n";

    #[test]
    fn reads_the_model_and_the_dispatch_flags_in_a_fixed_order() {
        let m = Machine::from_cpuinfo(EPYC, BTreeMap::new());
        assert_eq!(m.cpu, "AMD EPYC");
        assert_eq!(m.isa, ["sse4_2", "avx", "avx2", "fma", "f16c"]);
        let x = Machine::from_cpuinfo(XEON, BTreeMap::new());
        assert_eq!(x.isa.len(), 12);
        assert_eq!(x.isa.last().map(String::as_str), Some("amx_bf16"));
        assert!(!m.same_kernels(&x), "AVX-512 and AVX2 machines differ");
    }

    #[test]
    fn pins_count_and_the_model_name_alone_does_not() {
        let a = Machine::from_cpuinfo(EPYC, BTreeMap::new());
        let mut b =
            Machine::from_cpuinfo(&EPYC.replace("AMD EPYC", "AMD EPYC 9B14"), BTreeMap::new());
        assert!(a.same_kernels(&b));
        b.kernel_env
            .insert("ATEN_CPU_CAPABILITY".into(), "default".into());
        assert!(!a.same_kernels(&b));
        assert!(b.describe().contains("ATEN_CPU_CAPABILITY=default"));
    }

    #[test]
    fn pins_only_what_is_unset_on_avx2_x86_and_not_when_opted_out() {
        let mut m = Machine::from_cpuinfo(EPYC, BTreeMap::new());
        m.arch = "x86_64".into();
        let none = |_: &str| false;
        fn keys(p: Vec<(&'static str, &'static str)>) -> Vec<&'static str> {
            p.into_iter().map(|(k, _)| k).collect()
        }
        assert_eq!(
            keys(kernel_pins(&m, none)),
            ["ATEN_CPU_CAPABILITY", "MKL_CBWR", "ONEDNN_MAX_CPU_ISA"]
        );
        // The user's own pin wins.
        assert_eq!(
            keys(kernel_pins(&m, |k| k == "MKL_CBWR")),
            ["ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA"]
        );
        assert!(kernel_pins(&m, |k| k == NATIVE_KERNELS_ENV).is_empty());
        // No AVX2: pinning avx2 would select instructions the CPU lacks.
        let old = Machine::from_cpuinfo("model name : Old\nflags : sse4_2 avx\n", BTreeMap::new());
        assert!(kernel_pins(
            &Machine {
                arch: "x86_64".into(),
                ..old
            },
            none
        )
        .is_empty());
        m.arch = "aarch64".into();
        assert!(kernel_pins(&m, none).is_empty());
    }

    #[test]
    fn an_unknown_os_gives_an_unknown_cpu_not_an_error() {
        let m = Machine::from_cpuinfo("", BTreeMap::new());
        assert_eq!(m.cpu, "unknown");
        assert!(m.isa.is_empty());
        assert!(m.logical_cpus >= 1);
    }
}
