//! ALOHA insertion: scripted demos are collected with their strategy labels,
//! deterministically per seed, and a failing variant can be told apart.

use demo_score_sim::collect::collect;

#[test]
fn collects_labelled_scripted_demos_deterministically() {
    let counts = vec![("peg-center".to_string(), 1), ("high-meet".to_string(), 1)];
    let a = collect("aloha-insertion", &counts, 0, &|_, _| {}).unwrap();
    assert_eq!(a.episodes.len(), 2);
    let labels: Vec<_> = a
        .episodes
        .iter()
        .map(|e| e.strategy.clone().unwrap())
        .collect();
    assert_eq!(labels, ["peg-center", "high-meet"]);
    for e in &a.episodes {
        assert_eq!(e.success, Some(1.0), "only successful replays are kept");
        let r = e.feature("next.reward").unwrap();
        assert_eq!(
            r.last(),
            Some(&4.0),
            "episodes end when the peg touches the pin"
        );
        assert_eq!(e.feature("observation.state").unwrap().len(), 14 * e.len);
        assert_eq!(
            e.feature("observation.environment_state").unwrap().len(),
            14 * e.len
        );
    }
    let b = collect("aloha-insertion", &counts, 0, &|_, _| {}).unwrap();
    assert_eq!(a.episodes, b.episodes, "same seed, same demos");
    let err = collect(
        "aloha-insertion",
        &[("peg-left".to_string(), 1)],
        0,
        &|_, _| {},
    )
    .unwrap_err();
    assert!(
        err.is_bad_input(),
        "an unknown strategy is the user's: {err:?}"
    );
    let err = err.to_string();
    assert!(
        err.contains("peg-center") && err.contains("high-meet"),
        "{err}"
    );
}
