//! `tlroa plot` writes readable PNG and SVG figures headless (bundled font),
//! the README's picture among them.
#![cfg(feature = "plot")]

use std::process::Command;

fn tlroa() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tlroa"))
}

#[test]
fn plot_writes_both_figures_as_png_and_svg() {
    let dir = std::env::temp_dir().join(format!("tlroa-plot-{}", std::process::id()));
    let out = tlroa()
        .args([
            "plot",
            "--preset",
            "paper-eq19",
            "--prefix",
            "eq19",
            "--out-dir",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for stem in ["eq19-phase-plane", "eq19-clearing", "eq19-answer"] {
        let png = std::fs::read(dir.join(format!("{stem}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{stem}");
        // A blank 1200×900 PNG compresses to a few kB; curves and text do not.
        assert!(png.len() > 50_000, "{stem}: {} bytes", png.len());
        let svg = std::fs::read_to_string(dir.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.starts_with("<svg"), "{stem}");
        assert!(
            svg.contains("28.4 kA/s") && svg.contains("42.6 kA/s"),
            "{stem}"
        );
    }
    let svg = std::fs::read_to_string(dir.join("eq19-phase-plane.svg")).unwrap();
    // The crossings of the post-clearing trajectory: the critical clearing
    // times. Regression values: today's engine's own output (`tlroa windows
    // --preset paper-eq19`), copied; the independent check of those times is
    // brute-force simulation in tests/engine.rs.
    for tc in ["0.383 s", "0.472 s", "0.674 s", "0.162 s"] {
        assert!(svg.contains(tc), "{tc}");
    }
    // The answer: every critical clearing time at its lane's edge (the same
    // regression values of today's engine; brute force: tests/engine.rs).
    let svg = std::fs::read_to_string(dir.join("eq19-answer.svg")).unwrap();
    for tc in [
        "0.383", "0.472", "0.674", "0.745", "0.882", "0.950", "0.162",
    ] {
        // A text of its own (not part of "0.383 s (28.4 kA/s)").
        assert!(svg.lines().any(|l| l.trim() == tc), "{tc}");
    }
    assert!(svg.contains("SCR 1.11"));
    std::fs::remove_dir_all(&dir).ok();
}

/// `--figure` draws only the figures asked for: the README's picture is
/// remade with `tlroa plot --preset paper-eq19 --figure answer`.
#[test]
fn plot_draws_only_the_figures_asked_for() {
    let dir = std::env::temp_dir().join(format!("tlroa-plot-one-{}", std::process::id()));
    let out = tlroa()
        .args([
            "plot",
            "--preset",
            "paper-eq19",
            "--figure",
            "answer",
            "--out-dir",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["tlroa-answer.png", "tlroa-answer.svg"]);
    // The committed README picture is this figure, the same size.
    let readme =
        std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md"))
            .unwrap();
    assert!(readme.contains("assets/readme/answer-paper-eq19.png"));
    let committed = std::fs::read(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("assets/readme/answer-paper-eq19.png"),
    )
    .unwrap();
    let fresh = std::fs::read(dir.join("tlroa-answer.png")).unwrap();
    assert_eq!(&committed[16..24], &fresh[16..24], "PNG width and height");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_plot_arguments_are_one_line_and_exit_2() {
    let out = tlroa().args(["plot", "--width", "5"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
}
