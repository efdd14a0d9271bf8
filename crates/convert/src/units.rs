//! Units and axes: the similarity transform from BVH space to glTF space (metres, +Y up).
//!
//! BVH has no unit. `--scale auto` looks at the skeleton height and picks the unit (m, cm, mm,
//! inch, foot, or the CMU ASF unit) in which it is a plausible human height; when no unit or more
//! than one fits it keeps scale 1 and says so (see [`auto_scale`]). It always says what it chose
//! and why. The up axis is never guessed: `--up z` rotates a Z-up source
//! by -90 degrees about X: `(x, y, z) -> (x, z, -y)`, so +Z up becomes +Y up and +Y becomes -Z.

use glam::{DQuat, DVec3};

use bvh2gltf_core::Transform;

/// The source's up axis.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum UpAxis {
    /// +Y is up (the BVH convention and glTF's): no rotation.
    #[default]
    Y,
    /// +Z is up: rotated by -90 degrees about X into glTF's +Y up.
    Z,
}

/// How to choose output units per BVH unit.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum ScaleSetting {
    /// Decide from the skeleton height (see [`auto_scale`]).
    #[default]
    Auto,
    /// A fixed factor: glTF units per BVH unit.
    Factor(f64),
}

impl std::str::FromStr for ScaleSetting {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s.eq_ignore_ascii_case("auto") {
            return Ok(ScaleSetting::Auto);
        }
        match s.parse::<f64>() {
            Ok(f) if f.is_finite() && f > 0.0 => Ok(ScaleSetting::Factor(f)),
            _ => Err(format!(
                "scale must be 'auto' or a positive number, not '{s}'"
            )),
        }
    }
}

impl std::fmt::Display for ScaleSetting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ScaleSetting::Auto => f.write_str("auto"),
            ScaleSetting::Factor(x) => write!(f, "{x}"),
        }
    }
}

impl<'de> serde::Deserialize<'de> for ScaleSetting {
    /// `"auto"` or a positive number (a number or its text), as [`std::str::FromStr`] reads it.
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::{self, Visitor};
        struct V;
        impl Visitor<'_> for V {
            type Value = ScaleSetting;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("\"auto\" or a positive number")
            }
            fn visit_str<E: de::Error>(self, s: &str) -> Result<ScaleSetting, E> {
                s.parse().map_err(E::custom)
            }
            fn visit_f64<E: de::Error>(self, x: f64) -> Result<ScaleSetting, E> {
                // An f64's text parses back to the same value.
                self.visit_str(&x.to_string())
            }
            fn visit_i64<E: de::Error>(self, x: i64) -> Result<ScaleSetting, E> {
                self.visit_str(&x.to_string())
            }
            fn visit_u64<E: de::Error>(self, x: u64) -> Result<ScaleSetting, E> {
                self.visit_str(&x.to_string())
            }
        }
        d.deserialize_any(V)
    }
}

/// The chosen scale and the reason, for reports.
#[derive(Clone, Debug, PartialEq)]
pub struct ScaleChoice {
    /// glTF units (metres) per BVH unit.
    pub factor: f64,
    /// Why this factor: shown to the user.
    pub reason: String,
    /// False when `auto` found no unit and kept scale 1: the output's units are unknown, so
    /// lengths are reported in BVH units rather than centimetres.
    pub known: bool,
}

/// A unit `auto` recognises: its name, metres per unit, and whether only a full body (head and
/// feet found by name) may be measured in it.
struct Unit {
    name: &'static str,
    plural: &'static str,
    metres: f64,
    full_body_only: bool,
}

/// The units `auto` recognises. Metric sizes cannot be mistaken for each other; inches, feet
/// and the CMU unit overlap with partial or toy skeletons, so they need a full body.
const UNITS: [Unit; 6] = [
    Unit {
        name: "m",
        plural: "metres",
        metres: 1.0,
        full_body_only: false,
    },
    Unit {
        name: "cm",
        plural: "centimetres",
        metres: 0.01,
        full_body_only: false,
    },
    Unit {
        name: "mm",
        plural: "millimetres",
        metres: 0.001,
        full_body_only: false,
    },
    Unit {
        name: "inch",
        plural: "inches",
        metres: 0.0254,
        full_body_only: true,
    },
    Unit {
        name: "foot",
        plural: "feet",
        metres: 0.3048,
        full_body_only: true,
    },
    // The CMU ASF unit: the lengths of the CMU database's ASF files (and of BVH files converted
    // from them) are inches times 0.45, so one unit is 0.0254 / 0.45 m.
    Unit {
        name: "CMU ASF unit",
        plural: "CMU ASF units",
        metres: 0.0254 / 0.45,
        full_body_only: true,
    },
];

/// Heights (metres) `auto` takes for a person.
pub const HUMAN_HEIGHT_M: std::ops::RangeInclusive<f64> = 1.0..=2.5;

/// Picks a scale from the body size (BVH units, see [`bvh2gltf_bvh::fk::body_size`]): the unit in
/// which the body is a plausible human height ([`HUMAN_HEIGHT_M`]).
///
/// m (1-2.5), cm (100-250) and mm (1000-2500) are taken from the size alone; inch (39.4-98.4),
/// foot (3.3-8.2) and the CMU ASF unit (17.7-44.3; the CMU conversions are about 26 units tall)
/// only when `full_body` (a head and a foot were found by name), because partial and toy
/// skeletons fall in those ranges too. When no unit fits, or two do (39.4-44.3 is inches and CMU
/// units alike), the factor stays 1 and the reason says so: a wrong guess is worse than none.
pub fn auto_scale(height: f64, full_body: bool) -> ScaleChoice {
    let fits: Vec<&Unit> = UNITS
        .iter()
        .filter(|u| HUMAN_HEIGHT_M.contains(&(height * u.metres)))
        .collect();
    let usable: Vec<&&Unit> = fits
        .iter()
        .filter(|u| full_body || !u.full_body_only)
        .collect();
    match usable.as_slice() {
        [u] => {
            let factor = u.metres;
            let name = u.name;
            let metres = height * factor;
            let plural = u.plural;
            // The texts of metres and centimetres are those of earlier versions (reports of
            // those files stay the same).
            let reason = match name {
                "m" => format!("auto: body is {height:.4} units tall, a human in metres; scale 1"),
                "cm" => format!(
                    "auto: body is {height:.4} units tall, a human in centimetres; scale 0.01 (cm -> m)"
                ),
                _ => format!(
                    "auto: body is {height:.4} units tall, a human in {plural} ({metres:.2} m); scale {factor} ({name} -> m)"
                ),
            };
            ScaleChoice {
                factor,
                reason,
                known: true,
            }
        }
        [] => {
            let why = if fits.is_empty() {
                "no human height in metres, centimetres, millimetres, inches, feet or CMU ASF units"
                    .to_string()
            } else {
                let names: Vec<&str> = fits.iter().map(|u| u.plural).collect();
                format!(
                    "a human in {} only if it were a full body, but no head and foot were found by name",
                    names.join(" or ")
                )
            };
            ScaleChoice {
                factor: 1.0,
                reason: format!(
                    "auto: body is {height:.4} units tall, {why}; kept scale 1, units unknown (set --scale)"
                ),
                known: false,
            }
        }
        many => {
            let names: Vec<String> = many
                .iter()
                .map(|u| format!("{} ({:.2} m)", u.plural, height * u.metres))
                .collect();
            ScaleChoice {
                factor: 1.0,
                reason: format!(
                    "auto: body is {height:.4} units tall, a human in {}; kept scale 1, units unknown (set --scale)",
                    names.join(" or ")
                ),
                known: false,
            }
        }
    }
}

/// Resolves a scale setting against a body size (see [`auto_scale`]).
pub fn choose_scale(setting: ScaleSetting, height: f64, full_body: bool) -> ScaleChoice {
    match setting {
        ScaleSetting::Auto => auto_scale(height, full_body),
        ScaleSetting::Factor(f) => ScaleChoice {
            factor: f,
            reason: format!("given: scale {f}"),
            known: true,
        },
    }
}

/// The similarity transform from BVH space to glTF space: `p_gltf = scale * (rotation * p_bvh)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Conversion {
    /// glTF units per BVH unit.
    pub scale: f64,
    /// Axis change (identity for Y-up sources).
    pub rotation: DQuat,
}

impl Conversion {
    /// The conversion for a scale factor and a source up axis.
    pub fn new(scale: f64, up: UpAxis) -> Conversion {
        let rotation = match up {
            UpAxis::Y => DQuat::IDENTITY,
            UpAxis::Z => DQuat::from_rotation_x(-std::f64::consts::FRAC_PI_2),
        };
        Conversion { scale, rotation }
    }

    /// A point from BVH space to glTF space.
    pub fn point(&self, p: DVec3) -> DVec3 {
        self.scale * (self.rotation * p)
    }

    /// A point from glTF space back to BVH space.
    pub fn point_back(&self, p: DVec3) -> DVec3 {
        self.rotation.inverse() * (p / self.scale)
    }

    /// A root joint's local transform from BVH space to glTF space (axis change applied in front).
    pub fn root(&self, t: &Transform) -> Transform {
        Transform {
            rotation: self.rotation * t.rotation,
            translation: self.point(t.translation),
        }
    }

    /// A non-root joint's local transform: only its translation is scaled.
    pub fn child(&self, t: &Transform) -> Transform {
        Transform {
            rotation: t.rotation,
            translation: t.translation * self.scale,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_scale_recognises_each_unit_by_human_height() {
        // (size in BVH units of a 1.75 m body, factor)
        let cases = [
            (1.75, 1.0),
            (175.0, 0.01),
            (1750.0, 0.001),
            (1.75 / 0.0254, 0.0254),
            (1.75 / 0.3048, 0.3048),
            (26.0, 0.0254 / 0.45),
        ];
        for (h, f) in cases {
            let c = auto_scale(h, true);
            assert_eq!(c.factor, f, "{h}: {}", c.reason);
            assert!(c.known, "{}", c.reason);
            assert!((h * c.factor - 1.75).abs() < 0.3, "{h}: {}", c.reason);
        }
        assert_eq!(
            auto_scale(26.0, true).reason,
            "auto: body is 26.0000 units tall, a human in CMU ASF units (1.47 m); scale 0.05644444444444444 (CMU ASF unit -> m)"
        );
        assert_eq!(
            auto_scale(170.0, true).reason,
            "auto: body is 170.0000 units tall, a human in centimetres; scale 0.01 (cm -> m)"
        );
    }

    #[test]
    fn auto_scale_keeps_1_and_says_units_unknown_when_unsure() {
        // Between metres and feet: nothing fits.
        let c = auto_scale(2.9, true);
        assert_eq!((c.factor, c.known), (1.0, false));
        assert!(c.reason.contains("units unknown"), "{}", c.reason);
        // Inches and CMU units both fit 42 units.
        let c = auto_scale(42.0, true);
        assert_eq!((c.factor, c.known), (1.0, false));
        assert!(
            c.reason
                .contains("inches (1.07 m) or CMU ASF units (2.37 m)"),
            "{}",
            c.reason
        );
        // A partial skeleton (no head or feet by name) is not measured in inches or CMU units...
        let c = auto_scale(66.0, false);
        assert_eq!((c.factor, c.known), (1.0, false));
        assert!(
            c.reason.contains("only if it were a full body"),
            "{}",
            c.reason
        );
        // ...but centimetres need no full body (as before).
        assert_eq!(auto_scale(170.0, false).factor, 0.01);
        assert_eq!(auto_scale(66.0, true).factor, 0.0254);
    }

    #[test]
    fn z_up_becomes_y_up() {
        let c = Conversion::new(1.0, UpAxis::Z);
        let up = c.point(DVec3::Z);
        assert!((up - DVec3::Y).length() < 1e-15, "{up}");
        let fwd = c.point(DVec3::Y);
        assert!((fwd - DVec3::NEG_Z).length() < 1e-15, "{fwd}");
        let p = DVec3::new(1.0, 2.0, 3.0);
        assert!((c.point_back(c.point(p)) - p).length() < 1e-14);
    }

    #[test]
    fn scale_parses_auto_and_positive_numbers_only() {
        assert_eq!("auto".parse::<ScaleSetting>(), Ok(ScaleSetting::Auto));
        assert_eq!(
            "0.01".parse::<ScaleSetting>(),
            Ok(ScaleSetting::Factor(0.01))
        );
        assert!("0".parse::<ScaleSetting>().is_err());
        assert!("-1".parse::<ScaleSetting>().is_err());
        assert!("nan".parse::<ScaleSetting>().is_err());
    }
}
