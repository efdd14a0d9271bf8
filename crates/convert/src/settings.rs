//! The conversion settings, spelled once: [`Settings`] holds every value; [`SettingsPatch`]
//! holds some of them, as a `[convert]` table or `[[rule]]` of `pipeline.toml` writes them (serde)
//! and as `bvh2gltf convert` takes them (clap, behind the `cli` feature); [`Settings::text`] is
//! their canonical text (the build manifest's key).

use std::fmt;

use serde::de::{self, DeserializeSeed, Deserializer, IntoDeserializer, MapAccess, Visitor};
use serde::Deserialize;

pub use crate::bounded::Tolerance;
pub use crate::clip::{FrameRange, Positions, RootMotion};
use crate::features::{Detector, FeatureSettings};
use crate::keys::{KeyMode, Space};
use crate::units::{ScaleSetting, UpAxis};

/// How the written file stores its data.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Compress {
    /// Core glTF 2.0 only: every runtime plays it.
    #[default]
    None,
    /// `EXT_meshopt_compression` (as `gltfpack -cc` writes): smaller, for runtimes that decode it.
    Meshopt,
}

impl Compress {
    /// The name used on the command line, in pipeline.toml and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Compress::None => "none",
            Compress::Meshopt => "meshopt",
        }
    }
}

/// How hard `--keys bounded` works for fewer keys.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Effort {
    /// Each key ends its segment as far as it reaches: about 4 times faster than `best`.
    Fast,
    /// The search of `best`, narrower: about 3 times faster than `best` for a few % more bytes.
    Balanced,
    /// Keys by a search over frames, each frame extending the partial key set whose next
    /// segment reaches farthest: fewer bytes.
    #[default]
    Best,
}

impl Effort {
    /// The name used on the command line, in pipeline.toml and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Effort::Fast => "fast",
            Effort::Balanced => "balanced",
            Effort::Best => "best",
        }
    }

    /// How a bounded fit at this effort searches for keys.
    pub fn key_search(self) -> crate::bounded::KeySearch {
        match self {
            Effort::Fast => crate::bounded::KeySearch::Greedy,
            Effort::Balanced => crate::bounded::KeySearch::Narrow,
            Effort::Best => crate::bounded::KeySearch::Wide,
        }
    }
}

/// Effector joints as given: detected by name, or listed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum EffectorList {
    /// Detect head, hands and feet by name (`auto`).
    Auto,
    /// These joints, by name.
    Named(Vec<String>),
}

impl EffectorList {
    fn into_setting(self) -> Option<Vec<String>> {
        match self {
            EffectorList::Auto => None,
            EffectorList::Named(v) => Some(v),
        }
    }
}

impl std::str::FromStr for EffectorList {
    type Err = String;
    /// `auto`, or joint names separated by commas.
    fn from_str(s: &str) -> Result<EffectorList, String> {
        if s.trim().eq_ignore_ascii_case("auto") {
            return Ok(EffectorList::Auto);
        }
        let names: Vec<String> = s.split(',').map(|n| n.trim().to_string()).collect();
        if names.iter().any(String::is_empty) {
            return Err(format!(
                "effectors `{s}` has an empty name: list joint names separated by commas, or write auto"
            ));
        }
        Ok(EffectorList::Named(names))
    }
}

impl<'de> Deserialize<'de> for EffectorList {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = EffectorList;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("\"auto\" or a list of joint names")
            }
            fn visit_str<E: de::Error>(self, s: &str) -> Result<EffectorList, E> {
                if s.eq_ignore_ascii_case("auto") {
                    Ok(EffectorList::Auto)
                } else {
                    Err(E::custom(format!(
                        "effectors must be \"auto\" or a list of joint names, not \"{s}\""
                    )))
                }
            }
            fn visit_seq<A: de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<EffectorList, A::Error> {
                let mut names = Vec::new();
                while let Some(n) = seq.next_element::<String>()? {
                    names.push(n);
                }
                if names.is_empty() {
                    return Err(de::Error::custom(
                        "effectors is an empty list: name joints, or write \"auto\" to detect them",
                    ));
                }
                Ok(EffectorList::Named(names))
            }
        }
        d.deserialize_any(V)
    }
}

/// Everything that decides the output of a conversion.
///
/// Build one from [`Settings::default`] and set fields, or apply a [`SettingsPatch`].
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct Settings {
    /// How key frames are chosen.
    pub keys: KeyMode,
    /// Feature detection (detector, threshold, speed floor) for [`KeyMode::Features`].
    pub detection: FeatureSettings,
    /// Where effector trajectories are measured for detection.
    pub space: Space,
    /// Effector joint names; None detects them (see [`crate::effectors`]).
    pub effectors: Option<Vec<String>>,
    /// Write IK target nodes and chain descriptions for a runtime IK pass.
    pub ik_targets: bool,
    /// Output units per BVH unit, or auto.
    pub scale: ScaleSetting,
    /// The source's up axis.
    pub up: UpAxis,
    /// Reject trailing lines after the declared frames instead of warning.
    pub strict: bool,
    /// The world-position bound of [`KeyMode::Bounded`].
    pub tolerance: Tolerance,
    /// How the file stores its data.
    pub compress: Compress,
    /// How hard [`KeyMode::Bounded`] works for fewer keys.
    pub effort: Effort,
    /// How position channels relate to the OFFSET.
    pub positions: Positions,
    /// The source's frame rate, replacing its `Frame Time` (None: as declared).
    pub source_fps: Option<f64>,
    /// The animation's name (None: the input's file stem).
    pub name: Option<String>,
    /// Source frames to keep.
    pub frames: Option<FrameRange>,
    /// Keep frames at or after this time (seconds).
    pub start: Option<f64>,
    /// Keep frames at or before this time (seconds).
    pub end: Option<f64>,
    /// Resample to this frame rate (None: keep the source's).
    pub fps: Option<f64>,
    /// What happens to the root's horizontal travel.
    pub root_motion: RootMotion,
    /// With `root_motion` in-place or extract, remove the root's heading too.
    pub remove_heading: bool,
    /// Add a skinned stick figure bound to the skin ([`crate::preview`]).
    pub preview_mesh: bool,
}

impl Default for Settings {
    fn default() -> Settings {
        Settings {
            keys: KeyMode::Features,
            detection: FeatureSettings::default(),
            space: Space::default(),
            effectors: None,
            ik_targets: false,
            scale: ScaleSetting::Auto,
            up: UpAxis::Y,
            strict: false,
            tolerance: Tolerance::default(),
            compress: Compress::None,
            effort: Effort::Best,
            positions: Positions::Auto,
            source_fps: None,
            name: None,
            frames: None,
            start: None,
            end: None,
            fps: None,
            root_motion: RootMotion::Keep,
            remove_heading: false,
            preview_mesh: false,
        }
    }
}

impl Settings {
    /// These settings with another key mode.
    pub fn with_keys(mut self, keys: KeyMode) -> Settings {
        self.keys = keys;
        self
    }

    /// These settings with another bound for bounded keys.
    pub fn with_tolerance(mut self, tolerance: Tolerance) -> Settings {
        self.tolerance = tolerance;
        self
    }

    /// These settings with another storage.
    pub fn with_compress(mut self, compress: Compress) -> Settings {
        self.compress = compress;
        self
    }

    /// These settings with another effort for bounded keys.
    pub fn with_effort(mut self, effort: Effort) -> Settings {
        self.effort = effort;
        self
    }

    /// These settings with another output scale.
    pub fn with_scale(mut self, scale: ScaleSetting) -> Settings {
        self.scale = scale;
        self
    }

    /// These settings with another source up axis.
    pub fn with_up(mut self, up: UpAxis) -> Settings {
        self.up = up;
        self
    }

    /// These settings with or without IK targets.
    pub fn with_ik_targets(mut self, ik_targets: bool) -> Settings {
        self.ik_targets = ik_targets;
        self
    }

    /// Sets every value the patch holds.
    pub fn apply(&mut self, p: &SettingsPatch) {
        let p = p.clone();
        let SettingsPatch {
            keys,
            detector,
            threshold,
            speed_floor,
            space,
            effectors,
            ik_targets,
            scale,
            up,
            strict,
            tolerance,
            compress,
            effort,
            positions,
            source_fps,
            name,
            frames,
            start,
            end,
            fps,
            root_motion,
            remove_heading,
            preview_mesh,
        } = p;
        if let Some(v) = keys {
            self.keys = v;
        }
        if let Some(v) = detector {
            self.detection.detector = v;
        }
        if let Some(v) = threshold {
            self.detection.threshold_deg = v;
        }
        if let Some(v) = speed_floor {
            self.detection.speed_floor = v;
        }
        if let Some(v) = space {
            self.space = v;
        }
        if let Some(v) = effectors {
            self.effectors = v.into_setting();
        }
        if let Some(v) = ik_targets {
            self.ik_targets = v;
        }
        if let Some(v) = scale {
            self.scale = v;
        }
        if let Some(v) = up {
            self.up = v;
        }
        if let Some(v) = strict {
            self.strict = v;
        }
        if let Some(v) = tolerance {
            self.tolerance = v;
        }
        if let Some(v) = compress {
            self.compress = v;
        }
        if let Some(v) = effort {
            self.effort = v;
        }
        if let Some(v) = positions {
            self.positions = v;
        }
        if let Some(v) = source_fps {
            self.source_fps = Some(v);
        }
        if let Some(v) = name {
            self.name = Some(v);
        }
        if let Some(v) = frames {
            self.frames = Some(v);
        }
        if let Some(v) = start {
            self.start = Some(v);
        }
        if let Some(v) = end {
            self.end = Some(v);
        }
        if let Some(v) = fps {
            self.fps = Some(v);
        }
        if let Some(v) = root_motion {
            self.root_motion = v;
        }
        if let Some(v) = remove_heading {
            self.remove_heading = v;
        }
        if let Some(v) = preview_mesh {
            self.preview_mesh = v;
        }
    }

    /// These settings with a patch applied.
    pub fn patched(&self, p: &SettingsPatch) -> Settings {
        let mut s = self.clone();
        s.apply(p);
        s
    }

    /// The canonical text of the settings: equal texts give equal outputs. Settings a mode does
    /// not read are left out where that keeps older texts valid (the tolerance outside bounded
    /// keys, compression when there is none).
    pub fn text(&self) -> String {
        // Every field is destructured, so a new setting cannot be forgotten here.
        let Settings {
            keys,
            detection,
            space,
            effectors,
            ik_targets,
            scale,
            up,
            strict,
            tolerance,
            compress,
            effort,
            positions,
            source_fps,
            name,
            frames,
            start,
            end,
            fps,
            root_motion,
            remove_heading,
            preview_mesh,
        } = self;
        let FeatureSettings {
            detector,
            threshold_deg,
            speed_floor,
        } = detection;
        let space = match space {
            Space::World => "world",
            Space::Root => "root",
        };
        let up = match up {
            UpAxis::Y => "y",
            UpAxis::Z => "z",
        };
        let effectors = match effectors {
            None => "auto".to_string(),
            Some(list) => format!("{list:?}"),
        };
        let mut t = format!(
            "keys={} detector={detector} threshold={threshold_deg} speed_floor={speed_floor} space={space} \
             scale={scale} up={up} effectors={effectors} ik_targets={ik_targets} strict={strict}",
            keys.name(),
        );
        if *keys == KeyMode::Bounded {
            t.push_str(&format!(" tolerance={tolerance}"));
        }
        if *compress != Compress::None {
            t.push_str(&format!(" compress={}", compress.name()));
        }
        // Settings added later are named only when they differ from their default, so the
        // texts (and manifests) of earlier builds stay valid.
        if *positions != Positions::default() {
            t.push_str(&format!(" positions={}", positions.name()));
        }
        if *keys == KeyMode::Bounded && *effort != Effort::default() {
            t.push_str(&format!(" effort={}", effort.name()));
        }
        if let Some(f) = source_fps {
            t.push_str(&format!(" source_fps={f}"));
        }
        if let Some(n) = name {
            t.push_str(&format!(" name={n:?}"));
        }
        if let Some(r) = frames {
            t.push_str(&format!(" frames={r}"));
        }
        if let Some(x) = start {
            t.push_str(&format!(" start={x}"));
        }
        if let Some(x) = end {
            t.push_str(&format!(" end={x}"));
        }
        if let Some(x) = fps {
            t.push_str(&format!(" fps={x}"));
        }
        if *root_motion != RootMotion::default() {
            t.push_str(&format!(" root_motion={}", root_motion.name()));
        }
        if *remove_heading {
            t.push_str(" remove_heading=true");
        }
        if *preview_mesh {
            t.push_str(" preview_mesh=true");
        }
        t
    }
}

/// Some conversion settings: a `[convert]` table or `[[rule]]` of pipeline.toml, or the options of
/// `bvh2gltf convert`. Absent values leave a setting as it is (see [`Settings::apply`]).
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
#[serde(deny_unknown_fields)]
#[non_exhaustive]
pub struct SettingsPatch {
    /// Which frames become keys: features (the motion's feature points), all (exact) or bounded
    /// (per-track keys within --tolerance) [default: features].
    #[cfg_attr(feature = "cli", arg(long, value_enum, value_name = "MODE"))]
    pub keys: Option<KeyMode>,
    /// Feature detector for --keys features: paper (spherical angles, consecutive frames), angle
    /// (angle between motion vectors, with a speed floor) or angle-since-key (against the
    /// direction at the last kept frame) [default: angle-since-key].
    #[cfg_attr(feature = "cli", arg(long))]
    pub detector: Option<Detector>,
    /// Direction change, in degrees, that makes a frame a feature (--keys features) [default: 30].
    #[serde(default, deserialize_with = "deserialize_non_negative")]
    #[cfg_attr(
        feature = "cli",
        arg(long, value_name = "DEG", value_parser = parse_non_negative, allow_hyphen_values = true)
    )]
    pub threshold: Option<f64>,
    /// Slowest motion the angle detectors look at, as a fraction of the skeleton height per frame
    /// [default: 0.001].
    #[serde(default, deserialize_with = "deserialize_non_negative")]
    #[cfg_attr(
        feature = "cli",
        arg(long, value_name = "SHARE", value_parser = parse_non_negative, allow_hyphen_values = true)
    )]
    pub speed_floor: Option<f64>,
    /// Where effector trajectories are measured for feature detection [default: world].
    #[cfg_attr(feature = "cli", arg(long, value_enum))]
    pub space: Option<Space>,
    /// Effector joints, comma-separated, or auto (detect head, hands and feet by name) [default: auto].
    #[cfg_attr(feature = "cli", arg(long, value_name = "NAMES"))]
    pub effectors: Option<EffectorList>,
    /// Add an IK target node per effector and describe the IK chains in the animation's extras.
    #[cfg_attr(
        feature = "cli",
        arg(long, num_args = 0, default_missing_value = "true")
    )]
    pub ik_targets: Option<bool>,
    /// Output units per BVH unit: 'auto' (the unit, among m, cm, mm, inch, foot and the CMU ASF
    /// unit, in which the body is a plausible human height; else 1, with a warning) or a factor
    /// [default: auto].
    #[cfg_attr(feature = "cli", arg(long))]
    pub scale: Option<ScaleSetting>,
    /// The source's up axis [default: y].
    #[cfg_attr(feature = "cli", arg(long, value_enum))]
    pub up: Option<UpAxis>,
    /// Reject lines after the declared frames (extra frames, trailers) instead of ignoring them
    /// with a warning.
    #[cfg_attr(
        feature = "cli",
        arg(long, num_args = 0, default_missing_value = "true")
    )]
    pub strict: Option<bool>,
    /// Largest world-position error of --keys bounded, at every joint and frame: a share of the
    /// skeleton height (0.1%) or a length in output units read as metres (2mm, 0.5cm, 0.004m)
    /// [default: 0.1%].
    #[cfg_attr(feature = "cli", arg(long, allow_hyphen_values = true))]
    pub tolerance: Option<Tolerance>,
    /// How the file stores its data: none (core glTF 2.0) or meshopt (EXT_meshopt_compression,
    /// with --keys bounded) [default: none].
    #[cfg_attr(feature = "cli", arg(long, value_enum))]
    pub compress: Option<Compress>,
    /// How hard --keys bounded works for fewer keys: best (a search over frames for the keys
    /// whose segments reach farthest), balanced (the same search, narrower: about 3 times
    /// faster, a few % more core bytes) or fast (each segment as long as it reaches, about 4
    /// times faster, 5-22 % more core bytes) [default: best].
    #[cfg_attr(feature = "cli", arg(long, value_enum))]
    pub effort: Option<Effort>,
    /// How root and joint position channels relate to the OFFSET: replace (the channels are the
    /// translation), add (OFFSET + channels, as iClone writes) or auto (decided from the data;
    /// the report says which and why) [default: auto].
    #[cfg_attr(feature = "cli", arg(long, value_enum, value_name = "MODE"))]
    pub positions: Option<Positions>,
    /// The source's frame rate in frames per second, replacing its `Frame Time` (for files
    /// that declare a placeholder such as 1.0) [default: as declared].
    #[serde(default, deserialize_with = "deserialize_positive")]
    #[cfg_attr(
        feature = "cli",
        arg(long, value_name = "FPS", value_parser = parse_positive, allow_hyphen_values = true)
    )]
    pub source_fps: Option<f64>,
    /// Name of the animation [default: the input's file stem].
    #[cfg_attr(feature = "cli", arg(long, value_parser = parse_name))]
    pub name: Option<String>,
    /// Keep only these source frames: FIRST..LAST, 0-based, both kept (10..250, 10.., ..250);
    /// key times start at 0 on the first kept frame.
    #[cfg_attr(feature = "cli", arg(long, value_name = "FIRST..LAST", conflicts_with_all = ["start", "end"]))]
    pub frames: Option<FrameRange>,
    /// Keep only frames at or after this time, in seconds of the source.
    #[serde(default, deserialize_with = "deserialize_non_negative")]
    #[cfg_attr(
        feature = "cli",
        arg(long, value_name = "SECONDS", value_parser = parse_non_negative, allow_hyphen_values = true)
    )]
    pub start: Option<f64>,
    /// Keep only frames at or before this time, in seconds of the source.
    #[serde(default, deserialize_with = "deserialize_non_negative")]
    #[cfg_attr(
        feature = "cli",
        arg(long, value_name = "SECONDS", value_parser = parse_non_negative, allow_hyphen_values = true)
    )]
    pub end: Option<f64>,
    /// Resample to this frame rate: frame k is the source at k/FPS seconds as a LINEAR player
    /// shows it (exact at those times) [default: the source's rate].
    #[serde(default, deserialize_with = "deserialize_positive")]
    #[cfg_attr(
        feature = "cli",
        arg(long, value_name = "FPS", value_parser = parse_positive, allow_hyphen_values = true)
    )]
    pub fps: Option<f64>,
    /// The root's horizontal travel: keep, in-place (removed; vertical motion and rotations
    /// kept) or extract (removed from the hips and written on a root_motion node above them)
    /// [default: keep].
    #[cfg_attr(feature = "cli", arg(long, value_enum, value_name = "MODE"))]
    pub root_motion: Option<RootMotion>,
    /// With --root-motion in-place or extract, remove the root's heading too (its turn about
    /// the up axis since the first frame; extract writes it on the root_motion node).
    #[cfg_attr(
        feature = "cli",
        arg(long, num_args = 0, default_missing_value = "true")
    )]
    pub remove_heading: Option<bool>,
    /// Add a small skinned stick figure bound to the skin, so the file plays visibly in a viewer
    /// (one thin octahedron per bone, sized from the skeleton height) [default: off].
    #[cfg_attr(
        feature = "cli",
        arg(long, num_args = 0, default_missing_value = "true")
    )]
    pub preview_mesh: Option<bool>,
}

/// A non-empty animation name (command-line values).
pub fn parse_name(s: &str) -> Result<String, String> {
    if s.trim().is_empty() {
        Err("the animation name must not be empty".to_string())
    } else {
        Ok(s.to_string())
    }
}

impl SettingsPatch {
    /// Reads the value of one key (`keys`, `threshold`, ...) into the patch; an unknown key is
    /// an error. For readers that take a table key by key (pipeline.toml keeps each error at
    /// its key's line this way).
    pub fn set_key<'de, D: Deserializer<'de>>(
        &mut self,
        key: &str,
        value: D,
    ) -> Result<(), D::Error> {
        let one = SettingsPatch::deserialize(OneEntry {
            key: Some(key),
            value: Some(value),
        })?;
        self.merge(one);
        Ok(())
    }

    /// Takes every value `later` holds.
    pub fn merge(&mut self, later: SettingsPatch) {
        let SettingsPatch {
            keys,
            detector,
            threshold,
            speed_floor,
            space,
            effectors,
            ik_targets,
            scale,
            up,
            strict,
            tolerance,
            compress,
            effort,
            positions,
            source_fps,
            name,
            frames,
            start,
            end,
            fps,
            root_motion,
            remove_heading,
            preview_mesh,
        } = later;
        fn take<T>(to: &mut Option<T>, v: Option<T>) {
            if v.is_some() {
                *to = v;
            }
        }
        take(&mut self.keys, keys);
        take(&mut self.detector, detector);
        take(&mut self.threshold, threshold);
        take(&mut self.speed_floor, speed_floor);
        take(&mut self.space, space);
        take(&mut self.effectors, effectors);
        take(&mut self.ik_targets, ik_targets);
        take(&mut self.scale, scale);
        take(&mut self.up, up);
        take(&mut self.strict, strict);
        take(&mut self.tolerance, tolerance);
        take(&mut self.compress, compress);
        take(&mut self.effort, effort);
        take(&mut self.positions, positions);
        take(&mut self.source_fps, source_fps);
        take(&mut self.name, name);
        take(&mut self.frames, frames);
        take(&mut self.start, start);
        take(&mut self.end, end);
        take(&mut self.fps, fps);
        take(&mut self.root_motion, root_motion);
        take(&mut self.remove_heading, remove_heading);
        take(&mut self.preview_mesh, preview_mesh);
    }
}

/// A map of one entry whose value is another deserializer (see [`SettingsPatch::set_key`]).
struct OneEntry<'a, D> {
    key: Option<&'a str>,
    value: Option<D>,
}

impl<'de, D: Deserializer<'de>> Deserializer<'de> for OneEntry<'_, D> {
    type Error = D::Error;
    fn deserialize_any<V: Visitor<'de>>(self, v: V) -> Result<V::Value, D::Error> {
        v.visit_map(self)
    }
    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string
        bytes byte_buf option unit unit_struct newtype_struct seq tuple
        tuple_struct map struct enum identifier ignored_any
    }
}

impl<'de, D: Deserializer<'de>> MapAccess<'de> for OneEntry<'_, D> {
    type Error = D::Error;
    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, D::Error> {
        match self.key.take() {
            Some(k) => seed.deserialize(k.into_deserializer()).map(Some),
            None => Ok(None),
        }
    }
    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, D::Error> {
        match self.value.take() {
            Some(d) => seed.deserialize(d),
            None => Err(de::Error::custom("a key was read without its value")),
        }
    }
}

/// A finite number >= 0 (thresholds, speed floors, budgets), or the reason it is not.
pub fn non_negative(x: f64) -> Result<f64, String> {
    if x.is_finite() && x >= 0.0 {
        Ok(x)
    } else {
        Err(format!("must be a number >= 0, not {x}"))
    }
}

/// Parses a finite number >= 0 from text (command-line values).
pub fn parse_non_negative(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) => non_negative(v).map_err(|_| format!("must be a number >= 0, not '{s}'")),
        Err(_) => Err(format!("must be a number >= 0, not '{s}'")),
    }
}

/// A finite number > 0 (frame rates), or the message saying what is accepted.
pub fn positive(x: f64) -> Result<f64, String> {
    if x.is_finite() && x > 0.0 {
        Ok(x)
    } else {
        Err(format!("must be a number > 0, not {x}"))
    }
}

/// Parses a finite number > 0 from text (frame rates).
pub fn parse_positive(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) => positive(v).map_err(|_| format!("must be a number > 0, not '{s}'")),
        Err(_) => Err(format!("must be a number > 0, not '{s}'")),
    }
}

/// Deserializes an optional finite number > 0 (`#[serde(deserialize_with = ...)]`).
pub fn deserialize_positive<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    let x = f64::deserialize(d)?;
    positive(x).map(Some).map_err(de::Error::custom)
}

/// Deserializes an optional finite number >= 0 (`#[serde(deserialize_with = ...)]`).
pub fn deserialize_non_negative<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    let x = f64::deserialize(d)?;
    non_negative(x).map(Some).map_err(de::Error::custom)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reads one key from a JSON value (any self-describing format works).
    fn set(p: &mut SettingsPatch, key: &str, v: serde_json::Value) -> Result<(), String> {
        p.set_key(key, v).map_err(|e| e.to_string())
    }

    #[test]
    fn a_patch_sets_only_what_it_holds() {
        let mut p = SettingsPatch::default();
        set(&mut p, "keys", "all".into()).unwrap();
        set(&mut p, "threshold", 12.5.into()).unwrap();
        set(&mut p, "tolerance", "2mm".into()).unwrap();
        let s = Settings::default().patched(&p);
        assert_eq!(s.keys, KeyMode::All);
        assert_eq!(s.detection.threshold_deg, 12.5);
        assert_eq!(s.tolerance, Tolerance::Length(0.002));
        assert_eq!(s.detection.detector, Settings::default().detection.detector);
        assert_eq!(s.scale, ScaleSetting::Auto);
    }

    #[test]
    fn set_key_rejects_unknown_keys_and_bad_values() {
        let mut p = SettingsPatch::default();
        let e = set(&mut p, "threshhold", 3.into()).unwrap_err();
        assert!(e.contains("unknown field `threshhold`"), "{e}");
        let e = set(&mut p, "threshold", (-1.0).into()).unwrap_err();
        assert!(e.contains("must be a number >= 0"), "{e}");
        let e = set(&mut p, "tolerance", 0.1.into()).unwrap_err();
        assert!(e.contains("expected a string"), "{e}");
        assert_eq!(p, SettingsPatch::default());
    }

    #[test]
    fn text_names_the_tolerance_and_compression_only_where_they_apply() {
        let mut s = Settings::default();
        assert!(!s.text().contains("tolerance") && !s.text().contains("compress"));
        s.keys = KeyMode::Bounded;
        assert!(s.text().ends_with(" tolerance=0.1%"), "{}", s.text());
        s.compress = Compress::Meshopt;
        assert!(s.text().ends_with(" tolerance=0.1% compress=meshopt"));
    }

    #[test]
    fn text_names_the_effort_only_for_bounded_keys_and_off_its_default() {
        let mut s = Settings {
            effort: Effort::Fast,
            ..Settings::default()
        };
        assert!(!s.text().contains("effort"), "{}", s.text());
        s.keys = KeyMode::Bounded;
        assert!(s.text().ends_with(" effort=fast"), "{}", s.text());
        s.effort = Effort::Balanced;
        assert!(s.text().ends_with(" effort=balanced"), "{}", s.text());
        s.effort = Effort::Best;
        assert!(!s.text().contains("effort"), "{}", s.text());
        let mut p = SettingsPatch::default();
        set(&mut p, "effort", "balanced".into()).unwrap();
        assert_eq!(Settings::default().patched(&p).effort, Effort::Balanced);
        set(&mut p, "effort", "fast".into()).unwrap();
        assert_eq!(Settings::default().patched(&p).effort, Effort::Fast);
        assert!(set(&mut p, "effort", "hardest".into()).is_err());
    }

    #[test]
    fn positions_are_read_by_key_and_named_only_when_not_auto() {
        let mut p = SettingsPatch::default();
        set(&mut p, "positions", "add".into()).unwrap();
        let s = Settings::default().patched(&p);
        assert_eq!(s.positions, Positions::Add);
        assert!(s.text().ends_with(" positions=add"), "{}", s.text());
        assert!(!Settings::default().text().contains("positions"));
        let e = set(&mut p, "positions", "both".into()).unwrap_err();
        assert!(e.contains("unknown variant `both`"), "{e}");
    }

    #[test]
    fn effector_lists_parse_from_text() {
        assert_eq!("auto".parse::<EffectorList>(), Ok(EffectorList::Auto));
        assert_eq!(
            "Head, LeftHand".parse::<EffectorList>(),
            Ok(EffectorList::Named(vec!["Head".into(), "LeftHand".into()]))
        );
        assert!("Head,,LeftHand".parse::<EffectorList>().is_err());
    }
}
