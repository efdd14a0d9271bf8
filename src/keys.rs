//! Key selection: which BVH frames become glTF keyframes.

use crate::bvh::Bvh;

/// How key frames are chosen.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum KeyMode {
    /// Every frame is a key: the output reproduces the BVH exactly (up to float32).
    #[default]
    All,
}

impl KeyMode {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            KeyMode::All => "all",
        }
    }
}

/// The kept frames (sorted, unique) for a mode.
pub fn select(bvh: &Bvh, mode: KeyMode) -> Vec<usize> {
    match mode {
        KeyMode::All => (0..bvh.frames).collect(),
    }
}
