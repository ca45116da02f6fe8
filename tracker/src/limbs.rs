//! The skeleton's limbs, found from the body tree: the subtree of every child of a branching
//! body whose own subtree does not branch (for the humanoid: both arms, both legs and the
//! head). A limb is what the tracker loses as a whole when few cameras see it — its
//! markers can swap, fold back or drift while the trunk stays right — so re-acquisition
//! works limb by limb.
use trellis_model::subject::Subject;

/// One limb: the subtree the tracker re-acquires as a whole.
#[derive(Clone, Debug, PartialEq)]
pub struct Limb {
    /// The limb's root body (its attachment to the trunk).
    pub root: usize,
    /// Tangent (dof) indices of the limb's joints.
    pub dofs: Vec<usize>,
    /// qpos addresses of the same joints.
    pub qpos: Vec<usize>,
    /// Indices of the markers on the limb.
    pub markers: Vec<usize>,
}

/// The limbs of `subject` that carry at least one marker, in body order.
pub fn limbs(subject: &Subject) -> Vec<Limb> {
    let model = &subject.model;
    let parent: Vec<usize> = model.body_parentid().iter().map(|&p| p as usize).collect();
    let nbody = parent.len();
    let children = |b: usize| -> Vec<usize> { (1..nbody).filter(|&c| parent[c] == b).collect() };
    // Does the subtree of `b` branch anywhere?
    let branches = |b: usize| -> bool {
        let mut stack = vec![b];
        while let Some(x) = stack.pop() {
            let kids = children(x);
            if kids.len() > 1 {
                return true;
            }
            stack.extend(kids);
        }
        false
    };
    let in_subtree = |mut b: usize, root: usize| loop {
        if b == root {
            return true;
        }
        if b == 0 {
            return false;
        }
        b = parent[b];
    };
    let jnt_body = model.jnt_bodyid();
    let mut out = Vec::new();
    for b in 1..nbody {
        if children(b).len() < 2 {
            continue;
        }
        for root in children(b) {
            if branches(root) {
                continue;
            }
            let joints: Vec<_> = subject
                .joints
                .iter()
                .enumerate()
                .filter(|(j, _)| in_subtree(jnt_body[j + 1] as usize, root))
                .map(|(_, jt)| jt)
                .collect();
            let dofs: Vec<usize> = joints.iter().map(|j| j.dof).collect();
            let qpos: Vec<usize> = joints.iter().map(|j| j.qpos).collect();
            let markers: Vec<usize> = (0..subject.n_markers())
                .filter(|&m| in_subtree(subject.marker_bodies[m], root))
                .collect();
            if !markers.is_empty() && !dofs.is_empty() {
                out.push(Limb {
                    root,
                    dofs,
                    qpos,
                    markers,
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_humanoid_has_two_arms_two_legs_and_a_head() {
        let s = Subject::humanoid("paper15").unwrap();
        let limbs = limbs(&s);
        let names = |l: &Limb| -> Vec<&str> { l.markers.iter().map(|&m| s.marker_names[m].as_str()).collect() };
        let mut sets: Vec<Vec<&str>> = limbs.iter().map(names).collect();
        sets.sort();
        assert_eq!(
            sets,
            vec![
                vec!["HEAD"],
                vec!["LELB", "LWRA"],
                vec!["LKNE", "LANK", "LTOE"],
                vec!["RELB", "RWRA"],
                vec!["RKNE", "RANK", "RTOE"],
            ]
        );
        // Arms: 3 shoulder + 1 elbow dofs; legs: 3 hip + knee + ankle; head: 3.
        let mut sizes: Vec<usize> = limbs.iter().map(|l| l.dofs.len()).collect();
        sizes.sort();
        assert_eq!(sizes, vec![3, 4, 4, 5, 5]);
        // No dof belongs to two limbs, and none is the root's.
        let mut all: Vec<usize> = limbs.iter().flat_map(|l| l.dofs.clone()).collect();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), 21);
        assert!(all.iter().all(|&d| d >= 6));
    }
}
