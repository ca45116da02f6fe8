//! `trellis demo` on a short sequence: every figure is written (SVG, and PNG when the font is
//! there) at its size, the output lists it, the frame it shows really has hypotheses that
//! label it differently, and without a font the demo still succeeds with SVG only.
use std::path::Path;
use std::process::{Command, Output};
use trellis_bench::figures::{CAMERA_VIEWS_SIZE, HYPOTHESES_SIZE, TRELLIS_SIZE};

const SHORT: [&str; 6] = ["--duration", "4", "--sweep-duration", "1", "--sweep-seeds", "1"];

fn demo(out: &Path, font: Option<&str>) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_trellis"));
    cmd.args(["demo", "--out", out.to_str().unwrap()]).args(SHORT);
    if let Some(f) = font {
        cmd.env(trellis_bench::plot::FONT_ENV, f);
    }
    cmd.output().expect("the trellis binary runs")
}

/// Width and height of a PNG (from its IHDR chunk), or `None` if it is not a PNG.
fn png_size(bytes: &[u8]) -> Option<(u32, u32)> {
    let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
    (bytes.len() > 33 && bytes.starts_with(b"\x89PNG\r\n\x1a\n") && &bytes[12..16] == b"IHDR").then(|| (be(16), be(20)))
}

/// Width and height of an SVG written by plotters (`<svg width=".." height=".." …>`).
fn svg_size(text: &str) -> Option<(u32, u32)> {
    let head = text.strip_prefix("<svg ")?.split('>').next()?;
    let attr = |name: &str| -> Option<u32> {
        let rest = head.split(&format!("{name}=\"")).nth(1)?;
        rest.split('"').next()?.parse().ok()
    };
    text.trim_end()
        .ends_with("</svg>")
        .then_some(())
        .and(Some((attr("width")?, attr("height")?)))
}

/// Detections per camera in `frame` of a sequence (read through the model's sequence reader).
fn detections_in(seq: &Path, frame: usize, cameras: usize) -> Vec<usize> {
    let s = trellis_model::ObservedSequence::load(seq).unwrap();
    let n: Vec<usize> = s.observations.frames[frame].cameras.iter().map(Vec::len).collect();
    assert_eq!(n.len(), cameras);
    n
}

#[test]
fn the_demo_draws_every_figure_of_a_frame_where_the_hypotheses_disagree() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("demo");
    let o = demo(&out, None);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}\n{}", stdout, String::from_utf8_lossy(&o.stderr));
    let figs = out.join("figures");
    let png = trellis_bench::plot::font().is_ok();
    for (name, size) in [
        ("camera_views", Some(CAMERA_VIEWS_SIZE)),
        ("hypotheses", Some(HYPOTHESES_SIZE)),
        ("trellis", Some(TRELLIS_SIZE)),
        ("accuracy_vs_cameras", None),
    ] {
        let svg_path = figs.join(format!("{name}.svg"));
        let svg = std::fs::read_to_string(&svg_path).unwrap_or_else(|e| panic!("{}: {e}", svg_path.display()));
        let s = svg_size(&svg).unwrap_or_else(|| panic!("{} is not an SVG", svg_path.display()));
        if let Some(size) = size {
            assert_eq!(s, size, "{}", svg_path.display());
        }
        assert!(
            stdout.contains(&svg_path.display().to_string()),
            "not listed: {name}.svg"
        );
        let png_path = figs.join(format!("{name}.png"));
        if png {
            let bytes = std::fs::read(&png_path).unwrap_or_else(|e| panic!("{}: {e}", png_path.display()));
            assert_eq!(
                png_size(&bytes),
                Some(s),
                "{} is not a PNG of the SVG's size",
                png_path.display()
            );
            assert!(
                stdout.contains(&png_path.display().to_string()),
                "not listed: {name}.png"
            );
        }
    }
    // The frame shown: at least two hypotheses, #1 and #2 label it differently, every
    // hypothesis labels every detection of that frame, and the disputed detections are marked.
    let chosen: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(figs.join("chosen_frame.json")).unwrap()).unwrap();
    let frame = chosen["frame"].as_u64().unwrap() as usize;
    let hyps = chosen["hypotheses"].as_array().unwrap();
    assert!(hyps.len() >= 2, "{chosen}");
    assert_ne!(
        hyps[0]["labels"], hyps[1]["labels"],
        "the hypotheses at frame {frame} agree"
    );
    assert_eq!(hyps[0]["log_prob"].as_f64(), Some(0.0));
    assert!(hyps[1]["log_prob"].as_f64().unwrap() <= 0.0);
    let counts = detections_in(&out.join("paper"), frame, 2);
    for h in hyps {
        let per_camera: Vec<usize> = h["labels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_array().unwrap().len())
            .collect();
        assert_eq!(per_camera, counts, "frame {frame}: labels do not match the detections");
    }
    let disputed = chosen["disputed"].as_array().unwrap();
    assert!(disputed
        .iter()
        .flat_map(|c| c.as_array().unwrap())
        .any(|d| d.as_bool() == Some(true)));
    assert!(stdout.contains(&format!("frame {frame} ")), "{stdout}");
}

#[test]
fn without_the_font_the_demo_writes_svg_only_and_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("demo");
    let o = demo(&out, Some("/nonexistent/font.ttf"));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("warning: no font at /nonexistent/font.ttf"), "{stderr}");
    let figs = out.join("figures");
    for name in ["camera_views", "hypotheses", "trellis", "accuracy_vs_cameras"] {
        let svg = std::fs::read_to_string(figs.join(format!("{name}.svg"))).unwrap();
        assert!(svg_size(&svg).is_some(), "{name}.svg");
        assert!(!figs.join(format!("{name}.png")).exists(), "{name}.png without a font");
    }
}
