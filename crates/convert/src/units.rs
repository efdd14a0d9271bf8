//! Units and axes: the similarity transform from BVH space to glTF space (metres, +Y up).
//!
//! BVH has no unit. `--scale auto` looks at the skeleton height and picks centimetres -> metres
//! only when the height is clearly that of a human in centimetres; it never guesses otherwise and
//! always says what it chose and why. The up axis is never guessed: `--up z` rotates a Z-up source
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
}

/// Picks a scale from the body size (BVH units, see [`bvh2gltf_bvh::fk::body_size`]): cm -> m for a
/// human-sized skeleton in cm.
///
/// Sizes from 100 to 250 read as centimetres (a person 1.0-2.5 m tall); 1.0 to 2.5 as metres.
/// Anything else (the CMU conversions are about 26 units tall; Second Life files are in inches)
/// keeps the factor 1 and says so, because a wrong guess is worse than no guess.
pub fn auto_scale(height: f64) -> ScaleChoice {
    if (100.0..=250.0).contains(&height) {
        ScaleChoice {
            factor: 0.01,
            reason: format!(
                "auto: body is {height:.4} units tall, a human in centimetres; scale 0.01 (cm -> m)"
            ),
        }
    } else if (1.0..=2.5).contains(&height) {
        ScaleChoice {
            factor: 1.0,
            reason: format!("auto: body is {height:.4} units tall, a human in metres; scale 1"),
        }
    } else {
        ScaleChoice {
            factor: 1.0,
            reason: format!(
                "auto: body is {height:.4} units tall, neither clearly centimetres (100-250) nor metres (1-2.5); \
                 kept scale 1 (set --scale to convert)"
            ),
        }
    }
}

/// Resolves a scale setting against a skeleton height.
pub fn choose_scale(setting: ScaleSetting, height: f64) -> ScaleChoice {
    match setting {
        ScaleSetting::Auto => auto_scale(height),
        ScaleSetting::Factor(f) => ScaleChoice {
            factor: f,
            reason: format!("given: scale {f}"),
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
    fn auto_scale_only_converts_clear_centimetres() {
        assert_eq!(auto_scale(170.0).factor, 0.01);
        assert_eq!(auto_scale(1.7).factor, 1.0);
        // CMU-style 26-unit skeletons are left alone, and the reason says so
        let c = auto_scale(26.3);
        assert_eq!(c.factor, 1.0);
        assert!(c.reason.contains("neither"), "{}", c.reason);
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
