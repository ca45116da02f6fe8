//! Subject mismatch: the simulated subject differs from the model written for the tracker by
//! the scene's scale, limb-length and marker-placement options; by default they match exactly.
use std::path::Path;
use trellis_sim::{simulate, Scene};

fn paper(extra: &str) -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/paper.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("[subject]\n", &format!("[subject]\n{extra}\n"));
    let mut s = Scene::from_toml(&path, &text).unwrap();
    s.duration = 0.4;
    s
}

/// Largest distance between the truth's markers and the nominal model's markers at the true pose.
fn worst_model_error(scene: &Scene) -> f64 {
    let seq = simulate(scene, &|_| {}).unwrap();
    let nominal = trellis_model::Subject::from_xml(&seq.subject_xml, &seq.meta.markers).unwrap();
    let mut d = nominal.data();
    let mut worst: f64 = 0.0;
    for (q, truth) in seq.truth.poses.iter().zip(&seq.truth.markers) {
        nominal.set_pose(&mut d, q);
        for (a, b) in nominal.markers(&d).iter().zip(truth) {
            worst = worst.max((a - b).norm());
        }
    }
    worst
}

#[test]
fn default_subject_matches_its_model_exactly() {
    assert!(worst_model_error(&paper("")) < 1e-9);
}

#[test]
fn mismatch_moves_the_true_markers_away_from_the_model() {
    // 10 mm per axis: a marker moves by ~17 mm on average; the worst of 15 is well above 10 mm.
    let w = worst_model_error(&paper("marker_offset_mm = 10.0"));
    assert!(w > 0.01 && w < 0.1, "{w}");
    // 5% limb length: the feet end up centimetres away from where the model puts them.
    let w = worst_model_error(&paper("limb_length_pct = 5.0"));
    assert!(w > 0.01 && w < 0.3, "{w}");
    // A 10% larger subject: the head marker ~17 cm higher at most.
    let w = worst_model_error(&paper("scale = 1.1"));
    assert!(w > 0.05 && w < 0.3, "{w}");
}

#[test]
fn mismatch_options_are_checked() {
    let path = Path::new("bad.toml");
    let base = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/paper.toml")).unwrap();
    let e = Scene::from_toml(path, &base.replace("[subject]\n", "[subject]\nscale = 0.0\n"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("subject.scale"), "{e}");
}
