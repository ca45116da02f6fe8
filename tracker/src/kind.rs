//! The trackers Trellis offers, by name, so that the command line, the bench and the suites
//! plug them in at one place:
//!
//! * `mht` — the multiple hypothesis tracker with every mechanism (I = 8, J = 4);
//! * `sht` — the same tracker with one hypothesis (I = J = 1) and every other mechanism left
//!   on: the fair single-hypothesis baseline, so that MHT against SHT measures multiple
//!   hypotheses and nothing else;
//! * `3d` — the 3D-first labeller ([`crate::labeller3d`]), what commercial systems do;
//! * `sht-paper` — I = J = 1 with the mechanisms that need several hypotheses off (wide-gate
//!   re-association, limb re-acquisition, the other-facing slot, smoothing): the
//!   single-hypothesis tracker as Trellis compared it before the fair baseline;
//! * `mht-no-<mechanism>` — the MHT with one mechanism switched off, for the ablation table.
use crate::config::TrackerConfig;
use crate::labeller3d::Labeller3dConfig;
use crate::run::{track_sequence, track_sequence_3d, TrackRun};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use trellis_model::ObservedSequence;

/// A mechanism of the tracker beyond the paper's, each with its own switch.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Mechanism {
    /// Fitting the subject's shape while tracking.
    ShapeFit,
    /// The best hypothesis's wide-gate re-association.
    WideReassociation,
    /// Re-acquisition of suspect limbs.
    LimbReacquisition,
    /// Refreshes of limbs that leave detections unexplained.
    LimbRefresh,
    /// Fresh starts after a loss.
    Reinitialise,
    /// Fresh starts competing every second while tracking.
    PeriodicBirth,
    /// The slot kept for the best hypothesis facing the other way.
    OtherFacing,
    /// Two-sided relabelling of the chosen path.
    Smoothing,
    /// The leaders' second solve with the likelihood's visibility terms.
    VisibilitySolve,
    /// The motion prior in the pose solve.
    Prior,
    /// The prediction's uncertainty in the association's covariance.
    PredictionCovariance,
}

impl Mechanism {
    /// Every mechanism, in the order the ablation table lists them.
    pub const ALL: [Mechanism; 11] = [
        Mechanism::ShapeFit,
        Mechanism::WideReassociation,
        Mechanism::LimbReacquisition,
        Mechanism::LimbRefresh,
        Mechanism::Reinitialise,
        Mechanism::PeriodicBirth,
        Mechanism::OtherFacing,
        Mechanism::Smoothing,
        Mechanism::VisibilitySolve,
        Mechanism::Prior,
        Mechanism::PredictionCovariance,
    ];

    /// The tracker name of the MHT without this mechanism.
    fn without_name(self) -> &'static str {
        match self {
            Mechanism::ShapeFit => "mht-no-shape-fit",
            Mechanism::WideReassociation => "mht-no-wide-reassociation",
            Mechanism::LimbReacquisition => "mht-no-limb-reacquisition",
            Mechanism::LimbRefresh => "mht-no-limb-refresh",
            Mechanism::Reinitialise => "mht-no-reinitialise",
            Mechanism::PeriodicBirth => "mht-no-periodic-birth",
            Mechanism::OtherFacing => "mht-no-other-facing",
            Mechanism::Smoothing => "mht-no-smoothing",
            Mechanism::VisibilitySolve => "mht-no-visibility-solve",
            Mechanism::Prior => "mht-no-prior",
            Mechanism::PredictionCovariance => "mht-no-prediction-covariance",
        }
    }

    /// Switches the mechanism off in `cfg`.
    pub fn switch_off(self, cfg: &mut TrackerConfig) {
        match self {
            Mechanism::ShapeFit => cfg.shape.enabled = false,
            Mechanism::WideReassociation => cfg.recovery.wide_reassociation = false,
            Mechanism::LimbReacquisition => cfg.recovery.limb_reacquisition = false,
            Mechanism::LimbRefresh => cfg.recovery.limb_refresh = false,
            Mechanism::Reinitialise => cfg.recovery.reinitialise = false,
            Mechanism::PeriodicBirth => cfg.recovery.birth_every_s = f64::INFINITY,
            Mechanism::OtherFacing => cfg.recovery.other_facing_slot = false,
            Mechanism::Smoothing => cfg.smoothing = false,
            Mechanism::VisibilitySolve => cfg.visibility_solve = false,
            Mechanism::Prior => cfg.motion.prior = false,
            Mechanism::PredictionCovariance => cfg.motion.prediction_covariance = false,
        }
    }
}

/// A tracker by name (see the module notes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum TrackerKind {
    /// The MHT with every mechanism.
    Mht,
    /// One hypothesis, every mechanism on: the fair baseline.
    Sht,
    /// The 3D-first labeller.
    ThreeD,
    /// One hypothesis with the multi-hypothesis mechanisms off.
    ShtPaper,
    /// The MHT without one mechanism.
    MhtWithout(Mechanism),
}

impl TrackerKind {
    /// The trackers a sweep compares unless told otherwise.
    pub const DEFAULT: [TrackerKind; 2] = [TrackerKind::Mht, TrackerKind::Sht];

    /// Every tracker, in the order tables and figures show them.
    pub fn all() -> Vec<TrackerKind> {
        let mut v = vec![
            TrackerKind::Mht,
            TrackerKind::Sht,
            TrackerKind::ThreeD,
            TrackerKind::ShtPaper,
        ];
        v.extend(Mechanism::ALL.map(TrackerKind::MhtWithout));
        v
    }

    /// The tracker called `s` (`mht`, `sht`, `3d`, `sht-paper`, `mht-no-<mechanism>`).
    pub fn parse(s: &str) -> Option<TrackerKind> {
        TrackerKind::all().into_iter().find(|t| t.name() == s.trim())
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            TrackerKind::Mht => "mht",
            TrackerKind::Sht => "sht",
            TrackerKind::ThreeD => "3d",
            TrackerKind::ShtPaper => "sht-paper",
            TrackerKind::MhtWithout(m) => m.without_name(),
        }
    }

    /// The known names, for error messages.
    pub fn names() -> String {
        TrackerKind::all()
            .iter()
            .map(|t| t.name())
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The MHT configuration of this tracker (`None` for the 3D-first labeller).
    pub fn config(self) -> Option<TrackerConfig> {
        let mut cfg = TrackerConfig::default();
        match self {
            TrackerKind::Mht => {}
            TrackerKind::Sht => {
                cfg.states = 1;
                cfg.hypotheses = 1;
            }
            TrackerKind::ThreeD => return None,
            TrackerKind::ShtPaper => cfg = TrackerConfig::with_hypotheses(1, 1),
            TrackerKind::MhtWithout(m) => m.switch_off(&mut cfg),
        }
        Some(cfg)
    }

    /// Tracks `seq` with this tracker's default settings.
    pub fn track(self, seq: ObservedSequence, progress: &dyn Fn()) -> TrackRun {
        match self.config() {
            Some(cfg) => track_sequence(seq, cfg, progress),
            None => track_sequence_3d(seq, Labeller3dConfig::default(), progress),
        }
    }
}

impl Serialize for TrackerKind {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for TrackerKind {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<TrackerKind, D::Error> {
        let s = String::deserialize(d)?;
        TrackerKind::parse(&s)
            .ok_or_else(|| serde::de::Error::custom(format!("unknown tracker `{s}` ({})", TrackerKind::names())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every name parses back to its tracker, names are distinct, and each ablation differs
    /// from the MHT in exactly its own switch; the fair baseline differs only in I and J.
    #[test]
    fn names_round_trip_and_ablations_switch_one_thing_off() {
        let all = TrackerKind::all();
        for t in &all {
            assert_eq!(TrackerKind::parse(t.name()), Some(*t));
        }
        let mut names: Vec<&str> = all.iter().map(|t| t.name()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), all.len());
        let mht = TrackerKind::Mht.config().unwrap();
        for m in Mechanism::ALL {
            let c = TrackerKind::MhtWithout(m).config().unwrap();
            assert_ne!(c, mht, "{m:?}");
            let mut back = c.clone();
            // Switching it off again changes nothing: it was the only difference.
            m.switch_off(&mut back);
            assert_eq!(back, c);
            let mut off = mht.clone();
            m.switch_off(&mut off);
            assert_eq!(off, c);
        }
        let sht = TrackerKind::Sht.config().unwrap();
        assert_eq!((sht.states, sht.hypotheses), (1, 1));
        assert_eq!(
            TrackerConfig {
                states: 8,
                hypotheses: 4,
                ..sht
            },
            mht
        );
        assert!(TrackerKind::ThreeD.config().is_none());
    }
}
