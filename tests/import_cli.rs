//! End-to-end tests of `trellis import`: a simulated sequence's detections, exported as the
//! import CSV (rows shuffled across frames, cameras by index and by name), come back as the
//! very same observations, which track to the very same result; the rig given as a
//! Pose2Sim calibration TOML tracks as well as the original; bad input is exit code 2 with
//! the file and line named and nothing written.
mod common;
use common::{accuracy, ok, simulate_paper, trellis};
use nalgebra::{Point3, Rotation3};
use std::fmt::Write as _;
use std::path::Path;
use trellis_model::Rig;

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The rig as Pose2Sim writes it: K, distortions, Rodrigues rotation, translation (m).
fn pose2sim_toml(rig: &Rig) -> String {
    let mut s = String::new();
    for (i, c) in rig.cameras.iter().enumerate() {
        let r = Rotation3::from_matrix_unchecked(c.rotation).scaled_axis();
        let d = c.distortion;
        let t = c.translation;
        let _ = write!(
            s,
            "[cam_{}]\nname = \"{}\"\nsize = [ {}.0, {}.0,]\n\
             matrix = [ [ {:?}, 0.0, {:?},], [ 0.0, {:?}, {:?},], [ 0.0, 0.0, 1.0,],]\n\
             distortions = [ {:?}, {:?}, {:?}, {:?},]\nrotation = [ {:?}, {:?}, {:?},]\n\
             translation = [ {:?}, {:?}, {:?},]\nfisheye = false\n\n",
            i + 1,
            c.name,
            c.width,
            c.height,
            c.fx,
            c.cx,
            c.fy,
            c.cy,
            d.k1,
            d.k2,
            d.p1,
            d.p2,
            r.x,
            r.y,
            r.z,
            t.x,
            t.y,
            t.z
        );
    }
    s + "[metadata]\nadjusted = false\nerror = 0.0\n"
}

/// The rigs have the same cameras: names, sizes, and projections of a few points within
/// `tol` px.
fn same_projections(a: &Rig, b: &Rig, tol: f64) {
    assert_eq!(a.cameras.len(), b.cameras.len());
    for (a, b) in a.cameras.iter().zip(&b.cameras) {
        assert_eq!((&a.name, a.width, a.height), (&b.name, b.width, b.height));
        for q in [
            Point3::new(0.1, 0.2, 1.0),
            Point3::new(-0.4, 0.3, 1.7),
            Point3::new(0.5, -0.5, 0.2),
        ] {
            let (ua, ub) = (a.project(&q).unwrap(), b.project(&q).unwrap());
            assert!((ua - ub).norm() < tol, "{} projects {q} to {ua} and {ub}", a.name);
        }
    }
}

#[test]
fn imported_detections_are_the_simulated_ones_and_track_alike() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |n: &str| tmp.path().join(n);
    let s = |n: &str| p(n).to_string_lossy().into_owned();
    simulate_paper(&p("seq"), "3", "4");
    let obs = p("seq/observations");
    let rig = Rig::load(&obs.join("rig.toml")).unwrap();
    // The import CSV: frames in reverse order, every other row's camera by name.
    let text = read(&obs.join("detections.csv"));
    let mut by_frame: Vec<Vec<String>> = Vec::new();
    for (i, line) in text.lines().skip(1).enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        let f: usize = cells[0].parse().unwrap();
        let c: usize = cells[1].parse().unwrap();
        let cam = if i % 2 == 0 {
            rig.cameras[c].name.clone()
        } else {
            c.to_string()
        };
        if by_frame.len() <= f {
            by_frame.resize(f + 1, Vec::new());
        }
        by_frame[f].push(format!("{f},{cam},{},{}", cells[2], cells[3]));
    }
    let csv = std::iter::once("frame,camera,x,y".to_string())
        .chain(by_frame.into_iter().rev().flatten())
        .collect::<Vec<_>>()
        .join("\n")
        + "\n";
    std::fs::write(p("dets.csv"), csv).unwrap();
    let import = |rig: &str, out: &str| {
        trellis(&[
            "import",
            "--detections",
            &s("dets.csv"),
            "--rig",
            rig,
            "--markers",
            "paper15",
            "--fps",
            "25",
            "--subject",
            obs.join("subject.xml").to_str().unwrap(),
            "--out",
            &s(out),
        ])
    };
    ok(&import(obs.join("rig.toml").to_str().unwrap(), "imp"));
    for f in ["detections.csv", "meta.toml", "subject.xml"] {
        assert_eq!(read(&p("imp/observations").join(f)), read(&obs.join(f)), "{f} differs");
    }
    // The rig is read and written again: the camera centre −Rᵀt may change in the last bit.
    same_projections(&rig, &Rig::load(&p("imp/observations/rig.toml")).unwrap(), 1e-9);
    assert!(!p("imp/truth").exists(), "an import has no truth");
    // Tracking the import is tracking the simulation.
    ok(&trellis(&["track", &s("seq"), "--out", &s("res-seq")]));
    ok(&trellis(&["track", &s("imp"), "--out", &s("res-imp")]));
    assert!(
        read(&p("res-seq").join("labels.csv")) == read(&p("res-imp").join("labels.csv")),
        "labels.csv differs"
    );

    // The same rig as a Pose2Sim calibration: the same projections, the same accuracy.
    std::fs::write(p("Calib.toml"), pose2sim_toml(&rig)).unwrap();
    ok(&import(&s("Calib.toml"), "imp-calib"));
    same_projections(&rig, &Rig::load(&p("imp-calib/observations/rig.toml")).unwrap(), 1e-6);
    ok(&trellis(&["track", &s("imp-calib"), "--out", &s("res-calib")]));
    let (want, got) = (accuracy(&p("res-seq"), &p("seq")), accuracy(&p("res-calib"), &p("seq")));
    eprintln!("detection accuracy: original rig {want:.4}, as a Pose2Sim calibration {got:.4}");
    assert!(want > 0.9, "{want}");
    assert!(
        (want - got).abs() < 0.005,
        "original rig {want}, calibration TOML {got}"
    );
}

#[test]
fn bad_imports_name_the_file_and_line_and_leave_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |n: &str| tmp.path().join(n);
    let qca = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/two_cameras.qca");
    let rig = Rig::load(&qca).unwrap();
    let (a, b) = (&rig.cameras[0].name, &rig.cameras[1].name);
    let cases: Vec<(String, &str)> = vec![
        (format!("frame,camera,x,y\n0,{a},10,20\n1,nope,3,4\n"), "dets.csv:3"),
        ("frame,camera,x,y\n0,0,10,20\n0,2,3,4\n".into(), "dets.csv:3"),
        ("frame,camera,x,y\n0,0,10\n".into(), "dets.csv:2"),
        ("frame,camera,x,y\n-1,0,10,20\n".into(), "dets.csv:2"),
        (format!("frame,camera,x,y\n0,{b},NaN,20\n"), "dets.csv:2"),
        ("frame,cam,u,v\n0,0,1,2\n".into(), "dets.csv:1"),
        ("frame,camera,x,y\n".into(), "no detections"),
    ];
    for (csv, want) in cases {
        std::fs::write(p("dets.csv"), &csv).unwrap();
        let o = trellis(&[
            "import",
            "--detections",
            p("dets.csv").to_str().unwrap(),
            "--rig",
            qca.to_str().unwrap(),
            "--markers",
            "paper15",
            "--fps",
            "100",
            "--out",
            p("out").to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{csv}: {err}");
        assert!(err.contains(want), "{csv}: expected `{want}` in {err}");
        assert!(!err.contains("panicked"), "{err}");
        let left: Vec<_> = std::fs::read_dir(tmp.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n != "dets.csv")
            .collect();
        assert!(left.is_empty(), "{csv}: left {left:?}");
    }
    // A good file against the .qca rig: cameras by name and index, one frame past a gap.
    std::fs::write(
        p("dets.csv"),
        format!("frame,camera,x,y\n0,{a},10,20\n2,1,30.5,40.25\n"),
    )
    .unwrap();
    let o = trellis(&[
        "import",
        "--detections",
        p("dets.csv").to_str().unwrap(),
        "--rig",
        qca.to_str().unwrap(),
        "--markers",
        "paper15",
        "--fps",
        "100",
        "--out",
        p("out").to_str().unwrap(),
    ]);
    ok(&o);
    assert_eq!(
        read(&p("out/observations/detections.csv")),
        "frame,camera,x,y\n0,0,10.0000,20.0000\n2,1,30.5000,40.2500\n"
    );
    assert!(read(&p("out/observations/meta.toml")).contains("frames = 3"));
}
