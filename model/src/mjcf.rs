//! A varied subject as MJCF text — the simulator's `truth/subject.xml`, the tracker's
//! calibrated `subject.xml` — the nominal model's file with the lengths and marker sites of
//! the varied body written in, everything else (comments, joints, limits, names) kept as it
//! was.
//!
//! The simulated body is compiled from that text, so `truth/subject.xml` is exactly the body
//! that was simulated (MuJoCo derives the rest — inertial frames, which it also uses to place
//! a body's only geom — as for any model). The text is checked against [`Subject::perturbed`]
//! (the compiled nominal model edited in place): if the file sets positions or sizes in ways
//! this rewrite does not follow (defaults classes, frames), the simulation stops with an error.
use crate::{Error, Result, Subject};
use mujoco_rs::prelude::*;
use nalgebra::Vector3;
use std::ops::Range;

/// How the simulated body differs from the nominal one (as [`Subject::perturbed`] takes it).
pub struct BodyEdit<'a> {
    /// Factor on every length.
    pub scale: f64,
    /// Per body id, the extra lengthening of its segment (factor `1 + limb[b]`).
    pub limb: &'a [f64],
    /// Per marker (the subject's marker order), the site's offset in its body's frame.
    pub offsets: &'a [Vector3<f64>],
}

/// The nominal subject with `edit` applied, compiled from its MJCF (`Subject::xml`).
pub fn varied_subject(nominal: &Subject, edit: &BodyEdit<'_>) -> Result<Subject> {
    let text = rewrite(nominal, edit).map_err(|m| Error::Model(format!("writing truth/subject.xml: {m}")))?;
    let compiled = MjModel::from_xml_string(&text)
        .map_err(|e| Error::Model(format!("truth/subject.xml does not compile: {e}")))?;
    let expected = nominal.perturbed(edit.scale, edit.limb, edit.offsets);
    let worst = largest_difference(&compiled, &expected.model);
    if worst > 1e-9 {
        return Err(Error::Model(format!(
            "the subject model sets positions or sizes this simulator cannot rewrite (defaults classes or frames?): truth/subject.xml would differ from the simulated body by {worst:.2e} m; give every body, geom and site its pos/size/fromto explicitly"
        )));
    }
    Subject::from_model(compiled, &text, &nominal.marker_names)
}

/// MJCF text with an XML comment put first (after an XML declaration, if any).
pub fn with_comment(text: &str, comment: &str) -> String {
    let header = format!("<!-- {} -->\n", comment.replace("--", "–"));
    match text.strip_prefix("<?xml") {
        Some(_) => {
            let end = text.find("?>").map_or(0, |i| i + 2);
            format!("{}\n{header}{}", &text[..end], text[end..].trim_start_matches('\n'))
        }
        None => format!("{header}{text}"),
    }
}

/// Largest difference of body, geom and site placements and geom sizes between two models.
fn largest_difference(a: &MjModel, b: &MjModel) -> f64 {
    type Rows<'a> = &'a [[f64; 3]];
    let pairs: [(Rows, Rows); 4] = [
        (a.body_pos(), b.body_pos()),
        (a.geom_pos(), b.geom_pos()),
        (a.geom_size(), b.geom_size()),
        (a.site_pos(), b.site_pos()),
    ];
    let mut worst: f64 = 0.0;
    for (x, y) in pairs {
        if x.len() != y.len() {
            return f64::INFINITY;
        }
        for (p, q) in x.iter().zip(y) {
            for k in 0..3 {
                worst = worst.max((p[k] - q[k]).abs());
            }
        }
    }
    worst
}

fn numbers(s: &str) -> Vec<f64> {
    s.split_whitespace().filter_map(|v| v.parse().ok()).collect()
}

fn text(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(" ")
}

/// The rewritten text: every `<body>`'s `pos`, every `<geom>`'s `pos`/`fromto`/`size` and
/// every `<site>`'s `pos`, with the values of the edited compiled model.
fn rewrite(nominal: &Subject, edit: &BodyEdit<'_>) -> std::result::Result<String, String> {
    let xml = &nominal.xml;
    let doc = roxmltree::Document::parse(xml).map_err(|e| e.to_string())?;
    let m = &nominal.model;
    let parent = m.body_parentid();
    let limb = |b: usize| 1.0 + edit.limb.get(b).copied().unwrap_or(0.0);
    let mut marker_of_site = vec![None; m.site_pos().len()];
    for (k, &s) in nominal.marker_sites.iter().enumerate() {
        marker_of_site[s] = Some(k);
    }
    // (range to replace, or an insertion point after the tag name, and the new text)
    let mut edits: Vec<(Range<usize>, String)> = Vec::new();
    let set = |edits: &mut Vec<(Range<usize>, String)>, node: roxmltree::Node, attr: &str, value: String| match node
        .attribute_node(attr)
    {
        Some(a) => edits.push((a.range_value(), value)),
        None => {
            let at = node.range().start + 1 + node.tag_name().name().len();
            edits.push((at..at, format!(" {attr}=\"{value}\"")));
        }
    };
    let worldbody = doc
        .descendants()
        .find(|n| n.has_tag_name("worldbody"))
        .ok_or("no <worldbody>")?;
    let (mut next_body, mut next_geom, mut next_site) = (0usize, 0usize, 0usize);
    let id = |kind: MjtObjBase, node: roxmltree::Node, counter: &mut usize| {
        let by_name = node.attribute("name").and_then(|n| m.name_to_id(kind, n));
        let id = by_name.unwrap_or(*counter);
        *counter = id + 1;
        id
    };
    for node in worldbody.descendants().filter(|n| n.is_element()) {
        match node.tag_name().name() {
            "worldbody" => next_body = 1,
            "body" => {
                let b = id(MjtObjBase::mjOBJ_BODY, node, &mut next_body);
                let f = edit.scale * limb(parent[b] as usize);
                let p = m.body_pos()[b];
                if node.attribute("pos").is_some() || p != [0.0; 3] {
                    set(&mut edits, node, "pos", text(&p.map(|v| v * f)));
                }
            }
            "geom" => {
                let g = id(MjtObjBase::mjOBJ_GEOM, node, &mut next_geom);
                let f = limb(m.geom_bodyid()[g] as usize);
                let capsule = m.geom_type()[g] == MjtGeomBase::mjGEOM_CAPSULE;
                let size = m.geom_size()[g];
                if let Some(ft) = node.attribute("fromto") {
                    let ends: Vec<f64> = numbers(ft).iter().map(|v| v * edit.scale * f).collect();
                    set(&mut edits, node, "fromto", text(&ends));
                    set(&mut edits, node, "size", text(&[size[0] * edit.scale]));
                } else {
                    let p = m.geom_pos()[g];
                    if node.attribute("pos").is_some() || p != [0.0; 3] {
                        set(&mut edits, node, "pos", text(&p.map(|v| v * (edit.scale * f))));
                    }
                    let n = match m.geom_type()[g] {
                        MjtGeomBase::mjGEOM_SPHERE => 1,
                        MjtGeomBase::mjGEOM_CAPSULE => 2,
                        _ => 3,
                    };
                    let mut s: Vec<f64> = size[..n].iter().map(|v| v * edit.scale).collect();
                    if capsule {
                        s[1] *= f;
                    }
                    set(&mut edits, node, "size", text(&s));
                }
            }
            "site" => {
                let s = id(MjtObjBase::mjOBJ_SITE, node, &mut next_site);
                let f = edit.scale * limb(m.site_bodyid()[s] as usize);
                let mut p = m.site_pos()[s].map(|v| v * f);
                if let Some(o) = marker_of_site[s].and_then(|k| edit.offsets.get(k)) {
                    for a in 0..3 {
                        p[a] += o[a];
                    }
                }
                if node.attribute("pos").is_some() || p != [0.0; 3] {
                    set(&mut edits, node, "pos", text(&p));
                }
            }
            _ => {}
        }
    }
    edits.sort_by_key(|e| std::cmp::Reverse(e.0.start));
    let mut out = xml.clone();
    for (r, v) in edits {
        out.replace_range(r, &v);
    }
    Ok(out)
}
