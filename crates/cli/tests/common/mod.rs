//! Test helpers shared by the CLI's integration tests.

/// Screenshot the report in headless Chromium and check that charts were drawn
/// (enough non-white pixels, many colours). CI installs Chromium and sets
/// DEMO_SCORE_REQUIRE_CHROMIUM=1; elsewhere the check is skipped when no
/// Chromium is found.
pub fn renders_in_headless_chromium(html: &std::path::Path, tmp: &std::path::Path) {
    let chromium = std::env::var_os("DEMO_SCORE_CHROMIUM")
        .map(std::path::PathBuf::from)
        .or_else(|| {
            [
                "/usr/bin/chromium",
                "/usr/bin/chromium-browser",
                "/usr/bin/google-chrome",
            ]
            .iter()
            .map(std::path::PathBuf::from)
            .find(|p| p.exists())
        });
    let Some(chromium) = chromium else {
        assert!(
            std::env::var_os("DEMO_SCORE_REQUIRE_CHROMIUM").is_none(),
            "DEMO_SCORE_REQUIRE_CHROMIUM is set but no Chromium was found"
        );
        eprintln!("no Chromium found: skipping the report's render check");
        return;
    };
    let shot = tmp.join("report.png");
    let o = std::process::Command::new(&chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            "--window-size=1000,2400",
        ])
        .arg(format!(
            "--user-data-dir={}",
            tmp.join("chromium-profile").display()
        ))
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!("file://{}", html.display()))
        .output()
        .unwrap();
    assert!(
        shot.exists(),
        "no screenshot: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&shot).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let px = info.color_type.samples();
    let pixels: Vec<&[u8]> = buf[..info.buffer_size()].chunks_exact(px).collect();
    let ink = pixels
        .iter()
        .filter(|p| p[..3].iter().any(|&c| c < 200))
        .count();
    let colours: std::collections::BTreeSet<[u8; 3]> = pixels
        .iter()
        .map(|p| [p[0] & 0xF0, p[1] & 0xF0, p[2] & 0xF0])
        .collect();
    let fraction = ink as f64 / pixels.len() as f64;
    eprintln!(
        "report screenshot: {:.1}% ink, {} colour bins",
        100.0 * fraction,
        colours.len()
    );
    assert!(
        fraction > 0.02 && colours.len() > 20,
        "the report looks blank: {fraction} ink, {} colours",
        colours.len()
    );
}
