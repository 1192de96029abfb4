//! `demo-score train --policy-config`: a policy config as data.

use std::process::Command;

fn demo_score(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_demo-score"))
        .args(args)
        .output()
        .unwrap()
}

/// Three scripted gap-reach demos in `out`.
fn collect_demos(out: &str) {
    let o = demo_score(&[
        "collect",
        "--task",
        "gap-reach",
        "--strategy",
        "wide=3",
        "--out",
        out,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// A tiny diffusion config with a residual-MLP denoiser.
fn res_mlp_config(width: usize, batch: usize) -> serde_json::Value {
    serde_json::json!({
        "policy": "diffusion", "obs_horizon": 2, "pred_horizon": 8, "action_horizon": 4,
        "train_timesteps": 50, "inference_steps": 5, "prediction": "sample",
        "denoiser": {"kind": "res_mlp", "width": width, "blocks": 1, "expansion": 2, "timestep_embedding": 16},
        "optim": {"lr": 1e-3, "weight_decay": 1e-6, "beta1": 0.95, "beta2": 0.999,
                  "warmup_steps": 5, "cosine": true, "batch": batch},
        "ema_power": 0.75, "ema_max": 0.9999, "coherent_samples": 2
    })
}

#[test]
fn trains_from_a_policy_config_file_and_names_a_bad_one() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).display().to_string();
    collect_demos(&p("demos"));
    let config = res_mlp_config(32, 16);
    std::fs::write(p("policy.json"), config.to_string()).unwrap();
    let train = |cfg: &str, out: &str| {
        demo_score(&[
            "train",
            "--data",
            &p("demos"),
            "--policy-config",
            cfg,
            "--steps",
            "20",
            "--checkpoints",
            "1",
            "--threads",
            "1",
            "--out",
            out,
        ])
    };
    let o = train(&p("policy.json"), &p("run"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let saved: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("run/checkpoints/step_0000020/config.json"))
            .unwrap(),
    )
    .unwrap();
    assert_eq!(
        saved["config"], config,
        "the checkpoint records the config used"
    );

    // A config that does not parse: exit 2, naming the file and the field.
    std::fs::write(
        p("bad.json"),
        config.to_string().replace("\"res_mlp\"", "\"resnet\""),
    )
    .unwrap();
    let o = train(&p("bad.json"), &p("run2"));
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.json") && err.contains("resnet"), "{err}");
    assert!(!dir.path().join("run2").exists());
}

/// Same seed, same policy whatever kernels the CPU offers: a short training
/// as this machine runs it (the CLI pins LibTorch's code paths on x86-64
/// with AVX2, AVX-512 hosts included) must equal, byte for byte, the one an
/// AVX2 machine computes by itself (its own choice: ATen's `avx2` kernels,
/// MKL's and oneDNN's AVX2 branches). A third training on ATen's portable
/// kernels (`ATEN_CPU_CAPABILITY=default`, which a user's setting keeps)
/// must differ: the control that shows this comparison sees a change of
/// code path at all.
#[test]
fn the_same_seed_trains_the_same_policy_under_either_kernel_choice() {
    let machine = demo_score_experiment::machine::Machine::this();
    if machine.arch != "x86_64"
        || !["avx2", "fma"]
            .iter()
            .all(|f| machine.isa.iter().any(|i| i == f))
    {
        eprintln!("skipped: the pins exist for x86-64 with AVX2 and FMA only");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).display().to_string();
    collect_demos(&p("demos"));
    let config = res_mlp_config(64, 32);
    std::fs::write(p("policy.json"), config.to_string()).unwrap();
    let train = |name: &str, env: &[(&str, &str)]| -> Vec<u8> {
        let mut c = Command::new(env!("CARGO_BIN_EXE_demo-score"));
        for k in demo_score_experiment::machine::KERNEL_ENV {
            c.env_remove(k);
        }
        c.env_remove(demo_score_experiment::machine::NATIVE_KERNELS_ENV);
        let o = c
            .args([
                "train",
                "--data",
                &p("demos"),
                "--policy-config",
                &p("policy.json"),
            ])
            .args([
                "--steps",
                "30",
                "--checkpoints",
                "1",
                "--threads",
                "1",
                "--out",
                &p(name),
            ])
            .envs(env.iter().copied())
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        std::fs::read(
            dir.path()
                .join(name)
                .join("checkpoints/step_0000030/model.safetensors"),
        )
        .unwrap()
    };
    let here = train("here", &[]);
    let avx2_host = train(
        "avx2-host",
        &[
            (demo_score_experiment::machine::NATIVE_KERNELS_ENV, "1"),
            ("ATEN_CPU_CAPABILITY", "avx2"),
            ("MKL_CBWR", "AVX2"),
            ("ONEDNN_MAX_CPU_ISA", "AVX2"),
        ],
    );
    assert!(
        here == avx2_host,
        "this machine ({}) trained another policy than an AVX2 machine would",
        machine.describe()
    );
    let portable = train("portable", &[("ATEN_CPU_CAPABILITY", "default")]);
    assert!(
        portable != here,
        "ATen's portable kernels gave the same bytes: the comparison cannot see a code path"
    );
}
