//! `demo-score train --policy-config`: a policy config as data.

use std::process::Command;

fn demo_score(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_demo-score"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn trains_from_a_policy_config_file_and_names_a_bad_one() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name).display().to_string();
    let o = demo_score(&[
        "collect",
        "--task",
        "gap-reach",
        "--strategy",
        "wide=3",
        "--out",
        &p("demos"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let config = serde_json::json!({
        "policy": "diffusion", "obs_horizon": 2, "pred_horizon": 8, "action_horizon": 4,
        "train_timesteps": 50, "inference_steps": 5, "prediction": "sample",
        "denoiser": {"kind": "res_mlp", "width": 32, "blocks": 1, "expansion": 2, "timestep_embedding": 16},
        "optim": {"lr": 1e-3, "weight_decay": 1e-6, "beta1": 0.95, "beta2": 0.999,
                  "warmup_steps": 5, "cosine": true, "batch": 16},
        "ema_power": 0.75, "ema_max": 0.9999, "coherent_samples": 2
    });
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
