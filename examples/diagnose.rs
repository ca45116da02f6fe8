//! Developer diagnostic: for one frame of a tracked sequence, compare the tracker's view
//! (solved pose, visibility model) with the truth. `cargo run --release --example diagnose
//! -- SEQDIR RESDIR FRAME`.
use nalgebra::Point2;
use std::path::PathBuf;
use trellis_model::ObservedSequence;
use trellis_tracker::visibility::VisibilityModel;

fn read_rows(p: &PathBuf, frame: usize) -> Vec<Vec<String>> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect::<Vec<_>>())
        .filter(|v| v[0].parse::<usize>().ok() == Some(frame))
        .collect()
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let (seq, res, frame) = (
        PathBuf::from(&a[1]),
        PathBuf::from(&a[2]),
        a[3].parse::<usize>().unwrap(),
    );
    let obs = ObservedSequence::load(&seq).unwrap();
    let s = &obs.subject;
    let truth_q: Vec<f64> = read_rows(&seq.join("truth/pose.csv"), frame)[0][1..]
        .iter()
        .map(|v| v.parse().unwrap())
        .collect();
    let res_q: Vec<f64> = read_rows(&res.join("pose.csv"), frame)[0][1..]
        .iter()
        .map(|v| v.parse().unwrap_or(f64::NAN))
        .collect();
    let vis = read_rows(&seq.join("truth/visibility.csv"), frame);
    let tl = read_rows(&seq.join("truth/labels.csv"), frame);
    let rl = read_rows(&res.join("labels.csv"), frame);
    let mut d = s.data();
    s.set_pose(&mut d, &truth_q);
    let tm = s.markers(&d);
    let shapes = s.shapes(&d);
    s.set_pose(&mut d, &res_q);
    let rm = s.markers(&d);
    let model = VisibilityModel::default();
    for m in 0..s.n_markers() {
        let (t, r) = (tm[m], rm[m]);
        println!(
            "  {:5} truth ({:6.3},{:6.3},{:6.3}) solved ({:6.3},{:6.3},{:6.3})",
            s.marker_names[m], t.x, t.y, t.z, r.x, r.y, r.z
        );
    }
    for (c, cam) in obs.rig.cameras.iter().enumerate() {
        println!("camera {c}");
        let dets = &obs.observations.frames[frame].cameras[c];
        for m in 0..s.n_markers() {
            let name = &s.marker_names[m];
            let tv = vis
                .iter()
                .find(|r| r[1] == c.to_string())
                .map(|r| r[2 + m].clone())
                .unwrap_or_default();
            let v = model.visibility(&shapes, &tm[m], s.marker_bodies[m], cam);
            let tu = cam.project(&tm[m]).unwrap_or(Point2::new(f64::NAN, f64::NAN));
            let ru = cam.project(&rm[m]).unwrap_or(Point2::new(f64::NAN, f64::NAN));
            let td: Vec<String> = tl
                .iter()
                .filter(|r| r[1] == c.to_string() && r[3].split('+').any(|x| x == name))
                .map(|r| r[2].clone())
                .collect();
            let rd: Vec<String> = rl
                .iter()
                .filter(|r| r[1] == c.to_string() && &r[3] == name)
                .map(|r| r[2].clone())
                .collect();
            println!(
                "  {name:5} truth-vis {tv} model-v {v:.3} truth uv ({:7.1},{:7.1}) solved uv ({:7.1},{:7.1}) 3D err {:5.1} mm  truth det {:?} tracker det {:?}",
                tu.x, tu.y, ru.x, ru.y, 1000.0 * (tm[m] - rm[m]).norm(), td, rd
            );
        }
        for (i, p) in dets.iter().enumerate() {
            let t = tl
                .iter()
                .find(|r| r[1] == c.to_string() && r[2] == i.to_string())
                .map(|r| r[3].clone())
                .unwrap_or_default();
            print!("[{i}:{t} ({:.1},{:.1})] ", p.x, p.y);
        }
        println!();
    }
}
