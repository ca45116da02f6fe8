//! `trellis import`: one's own 2D detections, calibration and marker set into a sequence
//! folder (observations only) that `trellis track` reads. The detections file is a CSV with
//! the header `frame,camera,x,y`: `frame` counts from 0 (the sequence has as many frames as
//! the largest frame number + 1; a frame with no row has no detections); `camera` is the
//! camera's index in the rig (0-based, in the rig file's order) or its name in the rig;
//! `x, y` are pixels with (0, 0) the centre of the top-left pixel, x right, y down (OpenCV's
//! convention, docs/conventions.md). Rows may come in any order; within one frame and camera
//! they keep the file's order.
use crate::cli::rate;
use anyhow::{bail, Context, Result};
use clap::Args;
use nalgebra::Point2;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use trellis_model::detections::{CameraMeta, Frame, Meta, Observations, FORMAT, FORMAT_VERSION};
use trellis_model::subject::{marker_set, marker_set_names, HUMANOID_XML};
use trellis_model::{Rig, Staging, Subject};

/// The most frames an import may hold: 28 hours at 100 Hz, a guard against a garbled frame
/// number rather than a limit of the format.
const MAX_FRAMES: usize = 10_000_000;

#[derive(Args)]
pub struct ImportArgs {
    /// Detections CSV: header `frame,camera,x,y`; frame from 0, camera an index into the rig
    /// or a rig camera's name, x and y in pixels ((0, 0) = centre of the top-left pixel).
    #[arg(long, value_name = "FILE.csv")]
    pub detections: PathBuf,
    /// The calibration: a rig.toml, a Qualisys calibration (.qca, .qca.txt) or a
    /// Pose2Sim/anipose calibration TOML. World Z up, metres.
    #[arg(long, value_name = "FILE")]
    pub rig: PathBuf,
    /// The markers: a built-in set (paper15, fullbody) or a file with one site name of the
    /// subject model per line (`#` starts a comment).
    #[arg(long, value_name = "SET|FILE")]
    pub markers: String,
    /// Frame rate of the capture (Hz).
    #[arg(long, allow_negative_numbers = true)]
    pub fps: f64,
    /// Subject model (MJCF) whose sites are the markers [default: the built-in humanoid].
    #[arg(long, value_name = "FILE.xml")]
    pub subject: Option<PathBuf>,
    /// Output sequence folder (replaced if it already holds a Trellis sequence).
    #[arg(long)]
    pub out: PathBuf,
}

/// The marker names of `--markers`: a built-in set's, or a file's lines.
fn markers(spec: &str) -> Result<Vec<String>> {
    if let Some(set) = marker_set(spec) {
        return Ok(set);
    }
    let path = Path::new(spec);
    if !path.is_file() {
        bail!(
            "--markers `{spec}`: neither a built-in marker set ({}) nor a file",
            marker_set_names().join(", ")
        );
    }
    let text = trellis_model::error::read_to_string(path)?;
    let mut names: Vec<String> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let name = line.split('#').next().unwrap_or("").trim();
        if name.is_empty() {
            continue;
        }
        if name.contains(char::is_whitespace) || name.contains(',') {
            bail!("{}:{}: `{name}`: one marker name per line", path.display(), i + 1);
        }
        if names.iter().any(|n| n == name) {
            bail!("{}:{}: marker `{name}` is listed twice", path.display(), i + 1);
        }
        names.push(name.to_string());
    }
    if names.is_empty() {
        bail!("{}: --markers: the file lists no markers", path.display());
    }
    Ok(names)
}

/// Reads the detections CSV against `rig`. Errors name the file and line.
pub fn read_detections(path: &Path, text: &str, rig: &Rig) -> Result<(Observations, Vec<String>)> {
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim().trim_start_matches('\u{feff}') == "frame,camera,x,y" => {}
        _ => bail!("{}:1: expected the header `frame,camera,x,y`", path.display()),
    }
    // A name two cameras share cannot say which one: it maps to neither.
    let mut names: HashMap<&str, Option<usize>> = HashMap::new();
    for (i, c) in rig.cameras.iter().enumerate() {
        names
            .entry(c.name.as_str())
            .and_modify(|e| *e = None)
            .or_insert(Some(i));
    }
    let n_cams = rig.cameras.len();
    let mut rows: Vec<(usize, usize, Point2<f64>)> = Vec::new();
    let mut off_image = 0usize;
    for (i, line) in lines {
        let at = || format!("{}:{}", path.display(), i + 1);
        if line.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != 4 {
            bail!("{}: expected 4 values (frame,camera,x,y), found {}", at(), cells.len());
        }
        let frame: usize = cells[0]
            .parse()
            .ok()
            .filter(|&f| f < MAX_FRAMES)
            .with_context(|| format!("{}: frame `{}` is not a frame number from 0", at(), cells[0]))?;
        let camera = match cells[1].parse::<usize>() {
            Ok(c) if c < n_cams => c,
            Ok(c) if !names.contains_key(cells[1]) => {
                bail!(
                    "{}: camera {c} is not in the rig ({n_cams} cameras, 0 to {})",
                    at(),
                    n_cams - 1
                )
            }
            _ => match names.get(cells[1]) {
                Some(Some(c)) => *c,
                Some(None) => bail!(
                    "{}: camera `{}` names more than one camera of the rig; give its index",
                    at(),
                    cells[1]
                ),
                None => bail!(
                    "{}: camera `{}` is neither an index nor a camera of the rig ({})",
                    at(),
                    cells[1],
                    rig.cameras
                        .iter()
                        .map(|c| c.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            },
        };
        let num = |s: &str, what: &str| -> Result<f64> {
            let v: f64 = s
                .parse()
                .ok()
                .with_context(|| format!("{}: {what} `{s}` is not a number", at()))?;
            if !v.is_finite() {
                bail!("{}: {what} `{s}` is not a finite number", at());
            }
            Ok(v)
        };
        let p = Point2::new(num(cells[2], "x")?, num(cells[3], "y")?);
        if !rig.cameras[camera].in_image(&p) {
            off_image += 1;
        }
        rows.push((frame, camera, p));
    }
    if rows.is_empty() {
        bail!("{}: no detections", path.display());
    }
    let frames = rows.iter().map(|r| r.0).max().unwrap_or(0) + 1;
    let mut obs = Observations {
        frames: vec![
            Frame {
                cameras: vec![Vec::new(); n_cams]
            };
            frames
        ],
    };
    for (f, c, p) in rows {
        obs.frames[f].cameras[c].push(p);
    }
    let mut warnings = Vec::new();
    if off_image > 0 {
        warnings.push(format!(
            "{}: {off_image} detections lie outside their camera's image (kept)",
            path.display()
        ));
    }
    Ok((obs, warnings))
}

pub fn import(args: &ImportArgs) -> Result<()> {
    if !(args.fps.is_finite() && args.fps > 0.0 && args.fps <= 100_000.0) {
        bail!(
            "--fps {}: must be a positive number of frames per second (at most 100000)",
            args.fps
        );
    }
    // Checks --out, and builds beside it: an error below leaves nothing.
    let staging = Staging::new(&args.out)?;
    let rig = Rig::load(&args.rig).context("--rig")?;
    let names = markers(&args.markers)?;
    let subject_xml = match &args.subject {
        Some(p) => trellis_model::error::read_to_string(p).context("--subject")?,
        None => HUMANOID_XML.to_string(),
    };
    // The markers must be sites of the subject: compile it once to check.
    match &args.subject {
        Some(p) => Subject::load(p, &names).map(|_| ()).context("--subject")?,
        None => Subject::from_xml(&subject_xml, &names)
            .map(|_| ())
            .context("--markers (sites of the built-in humanoid)")?,
    }
    let text = trellis_model::error::read_to_string(&args.detections).context("--detections")?;
    let (observations, warnings) = read_detections(&args.detections, &text, &rig)?;
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    let meta = Meta {
        format: FORMAT.to_string(),
        version: FORMAT_VERSION,
        fps: args.fps,
        frames: observations.frames.len(),
        subject: "subject.xml".to_string(),
        markers: names,
        cameras: rig
            .cameras
            .iter()
            .map(|c| CameraMeta {
                name: c.name.clone(),
                width: c.width,
                height: c.height,
            })
            .collect(),
    };
    staging.commit_observations(&meta, &rig, &subject_xml, &observations)?;
    let dets: usize = observations.frames.iter().flat_map(|f| &f.cameras).map(Vec::len).sum();
    println!("wrote {}", args.out.display());
    println!(
        "  {} frames at {} Hz ({:.1} s), {} cameras, {} markers, {} detections",
        meta.frames,
        rate(meta.fps),
        meta.frames as f64 / meta.fps,
        meta.cameras.len(),
        meta.markers.len(),
        dets
    );
    println!("  track it with: trellis track {} --out RESDIR", args.out.display());
    Ok(())
}
