//! Rigid transforms (rotation then translation, f64), the one pose type of every crate.

use glam::{DQuat, DVec3};

/// A rigid transform: rotation then translation (`p' = rotation * p + translation`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform {
    /// Rotation part.
    pub rotation: DQuat,
    /// Translation part.
    pub translation: DVec3,
}

impl Transform {
    /// The identity transform.
    pub const IDENTITY: Transform = Transform {
        rotation: DQuat::IDENTITY,
        translation: DVec3::ZERO,
    };

    /// `self * child`: the child's transform expressed in this transform's parent space.
    pub fn compose(&self, child: &Transform) -> Transform {
        Transform {
            rotation: self.rotation * child.rotation,
            translation: self.translation + self.rotation * child.translation,
        }
    }

    /// Applies the transform to a point.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Transform {
        let r = self.rotation.inverse();
        Transform {
            rotation: r,
            translation: -(r * self.translation),
        }
    }
}
