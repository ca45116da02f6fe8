//! "A number or `[min, max]`": a scene value that is either fixed or drawn uniformly per
//! sequence, and the seeded random streams the variation draws from.
//!
//! Every concern (subject, start pose, sensor, each kind of event, the rig) has its own salted
//! ChaCha stream, and within it each drawn quantity its own stream number, so turning one
//! variation on or off never shifts the values of another.
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::Deserialize;
use std::fmt;

/// A fixed value or a uniform range `[min, max]` (a range with min = max is that value).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Draw {
    Fixed(f64),
    Uniform(f64, f64),
}

impl Draw {
    /// The smallest and largest value it can take.
    pub fn bounds(&self) -> (f64, f64) {
        match *self {
            Draw::Fixed(v) => (v, v),
            Draw::Uniform(a, b) => (a, b),
        }
    }

    pub fn is_range(&self) -> bool {
        matches!(self, Draw::Uniform(..))
    }

    /// The middle of the range (the value itself when fixed).
    pub fn mid(&self) -> f64 {
        let (a, b) = self.bounds();
        0.5 * (a + b)
    }

    /// A value: the fixed one, or uniform in `[min, max]`. A fixed value uses no random number.
    pub fn sample<R: Rng>(&self, rng: &mut R) -> f64 {
        match *self {
            Draw::Fixed(v) => v,
            Draw::Uniform(a, b) if b > a => rng.gen_range(a..=b),
            Draw::Uniform(a, _) => a,
        }
    }

    /// Checks that the value(s) are finite, min ≤ max and both within `[lo, hi]`; the message
    /// says what is wrong (the caller names the field).
    pub fn check(&self, lo: f64, hi: f64, unit: &str) -> Result<(), String> {
        let (a, b) = self.bounds();
        if !(a.is_finite() && b.is_finite()) {
            return Err("must be finite numbers".into());
        }
        if a > b {
            return Err(format!("the minimum {a} is above the maximum {b}"));
        }
        if a < lo || b > hi {
            let what = if self.is_range() { "both ends" } else { "the value" };
            return Err(format!(
                "{what} must be between {lo} and {hi}{unit} (got {})",
                self.text()
            ));
        }
        Ok(())
    }

    /// As written in a scene file.
    pub fn text(&self) -> String {
        match *self {
            Draw::Fixed(v) => format!("{v}"),
            Draw::Uniform(a, b) => format!("[{a}, {b}]"),
        }
    }
}

impl From<f64> for Draw {
    fn from(v: f64) -> Draw {
        Draw::Fixed(v)
    }
}

impl<'de> Deserialize<'de> for Draw {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Draw, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Draw;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number or a range [min, max]")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Draw, E> {
                Ok(Draw::Fixed(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Draw, E> {
                Ok(Draw::Fixed(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Draw, E> {
                Ok(Draw::Fixed(v as f64))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Draw, A::Error> {
                let mut v = Vec::with_capacity(2);
                while let Some(x) = seq.next_element::<f64>()? {
                    v.push(x);
                }
                match v[..] {
                    [a, b] => Ok(Draw::Uniform(a, b)),
                    _ => Err(de::Error::invalid_length(v.len(), &"a range of two numbers [min, max]")),
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// A random stream of one concern (`salt`) and quantity (`stream`) of a sequence's seed.
pub fn stream(seed: u64, salt: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ salt);
    rng.set_stream(stream);
    rng
}

/// Salts of the variation's random streams (distinct from the choreography's seed itself, the
/// subject-mismatch and the detector salts).
pub mod salt {
    pub const SUBJECT: u64 = 0x706f_7075_6c61_7469;
    pub const START: u64 = 0x7374_6172_745f_706f;
    pub const SENSOR: u64 = 0x7365_6e73_6f72_5f64;
    pub const DROPOUTS: u64 = 0x6472_6f70_6f75_7473;
    pub const EXITS: u64 = 0x6578_6974_735f_5f5f;
    pub const OCCLUSIONS: u64 = 0x6f63_636c_7573_696f;
    pub const RIG: u64 = 0x7261_6e64_5f72_6967;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Deserialize)]
    struct T {
        v: Draw,
    }

    #[test]
    fn numbers_and_ranges_parse_and_are_checked() {
        let p = |t: &str| toml::from_str::<T>(t).map(|t| t.v).map_err(|e| e.to_string());
        assert_eq!(p("v = 1").unwrap(), Draw::Fixed(1.0));
        assert_eq!(p("v = 0.5").unwrap(), Draw::Fixed(0.5));
        assert_eq!(p("v = [1, 2.5]").unwrap(), Draw::Uniform(1.0, 2.5));
        assert!(p("v = [1, 2, 3]").unwrap_err().contains("range of two numbers"));
        assert!(p("v = \"x\"").unwrap_err().contains("a number or a range"));
        assert!(Draw::Uniform(2.0, 1.0)
            .check(0.0, 5.0, "")
            .unwrap_err()
            .contains("minimum 2 is above the maximum 1"));
        assert!(Draw::Uniform(-1.0, 1.0)
            .check(0.0, 5.0, " m")
            .unwrap_err()
            .contains("between 0 and 5 m"));
        assert!(Draw::Fixed(f64::NAN).check(0.0, 5.0, "").is_err());
        assert!(Draw::Uniform(1.0, 1.0).check(0.0, 5.0, "").is_ok());
        let mut r = stream(1, 2, 3);
        for _ in 0..100 {
            let v = Draw::Uniform(1.0, 2.0).sample(&mut r);
            assert!((1.0..=2.0).contains(&v));
        }
        assert_eq!(Draw::Fixed(3.0).sample(&mut r), 3.0);
    }
}
