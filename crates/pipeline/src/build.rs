//! `build`: converts every input whose output is not up to date, in parallel, and removes the
//! outputs of inputs that are gone.
//!
//! An output is rebuilt when its input bytes, its effective settings or the tool version changed,
//! or when an output file is missing or was modified (see [`manifest::staleness`]). Outputs are
//! written by [`convert_file`] through a temporary file and a rename, so an interrupted build
//! leaves complete old or complete new files, never a truncated one; the manifest is saved the
//! same way, at most once a second while converting and once at the end, so a killed build loses at
//! most a second of bookkeeping (those outputs are rebuilt next time). One failing input never
//! stops the others.
//!
//! A `[[bundle]]` is one job: its clips are hashed together ([`manifest::bundle_sha256`]), it is
//! rebuilt when any of them or its settings changed, and written by [`convert_files`] (one file,
//! one animation per clip, every clip measured from the joined bytes).

use std::collections::BTreeSet;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use rayon::prelude::*;

use super::config::Config;
use super::inputs::{self, Input, Plan};
use super::lock::OutputLock;
use super::log::{shown, Log};
use super::manifest::ClipEntry;
use super::manifest::{self, Entry, Manifest};
use super::paths;
use super::{PipelineError, Result};
use bvh2gltf_convert::convert::{convert_file, convert_files, Report};

/// Options of `build`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BuildOptions {
    /// Worker threads (None: one per core).
    pub jobs: Option<usize>,
    /// Convert everything, up to date or not.
    pub force: bool,
    /// List outputs whose input is gone instead of removing them.
    pub keep_stale: bool,
    /// Fail at once when another process holds the output root's lock, instead of waiting.
    pub no_wait: bool,
    /// A test hook: stop the process at a named point (see [`TestStop`]).
    pub test_stop: Option<TestStop>,
}

/// Exit code of a process stopped by a [`TestStop`].
pub const TEST_STOP_EXIT: i32 = 86;

/// A test hook that ends the process (exit code [`TEST_STOP_EXIT`], no cleanup: as a kill would)
/// at a named point of a build, so tests of interrupted builds do not depend on timing. While
/// one is set, the manifest is saved at fixed points instead of once a second: after every
/// output with [`TestStop::AfterSaves`], otherwise only at the end.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TestStop {
    /// Right after the Nth output of this run is in place (its manifest entry not saved).
    AfterOutputs(usize),
    /// Right after the Nth save of the manifest in this run.
    AfterSaves(usize),
    /// While writing the Nth output file of this run: written in full to its temporary file,
    /// not yet renamed over the output.
    MidWrite(usize),
}

impl std::str::FromStr for TestStop {
    type Err = String;
    /// `outputs:N`, `saves:N` or `mid-write:N` (N >= 1).
    fn from_str(s: &str) -> std::result::Result<TestStop, String> {
        let bad = || {
            format!(
                "`{}`: expected outputs:N, saves:N or mid-write:N with N >= 1",
                shown(s)
            )
        };
        let (point, n) = s.split_once(':').ok_or_else(bad)?;
        let n: usize = n.parse().ok().filter(|&n| n > 0).ok_or_else(bad)?;
        match point {
            "outputs" => Ok(TestStop::AfterOutputs(n)),
            "saves" => Ok(TestStop::AfterSaves(n)),
            "mid-write" => Ok(TestStop::MidWrite(n)),
            _ => Err(bad()),
        }
    }
}

/// Output files a [`TestStop::MidWrite`] lets be written before it stops (0: none set).
static MID_WRITE_AT: AtomicUsize = AtomicUsize::new(0);
/// Output files written so far, for [`TestStop::MidWrite`].
static WRITES: AtomicUsize = AtomicUsize::new(0);

/// The write hook of [`TestStop::MidWrite`]: counts output files (not the manifest) and stops
/// the process before the rename of the Nth.
fn stop_mid_write(path: &Path) {
    if path
        .file_name()
        .is_some_and(|n| n == std::ffi::OsStr::new(manifest::FILE_NAME))
    {
        return;
    }
    if WRITES.fetch_add(1, Ordering::SeqCst) + 1 == MID_WRITE_AT.load(Ordering::SeqCst) {
        std::process::exit(TEST_STOP_EXIT);
    }
}

/// One conversion done.
#[derive(Clone, Debug)]
pub struct Converted {
    /// The input name.
    pub input: String,
    /// The output, relative to the configuration's folder (`out/walk.glb`).
    pub output: String,
    /// Why it was converted.
    pub reason: String,
    /// The conversion report (of a bundle: its first clip's, `bytes` the whole file's).
    pub report: Report,
    /// Of a bundle: every clip's report, in animation order (empty for a single file).
    pub clips: Vec<Report>,
}

impl Converted {
    /// Every clip's report: the bundle's clips, or the one report of a single file.
    pub fn reports(&self) -> &[Report] {
        if self.clips.is_empty() {
            std::slice::from_ref(&self.report)
        } else {
            &self.clips
        }
    }
}

/// One input that could not be converted.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Failure {
    /// The input name.
    pub input: String,
    /// The error.
    pub message: String,
    /// SHA-256 of the bytes that failed (None when they could not be read).
    pub input_sha256: Option<String>,
}

/// An output whose input is gone.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Stale {
    /// The output, relative to the output root.
    pub output: String,
    /// The input it was built from.
    pub input: String,
    /// Whether its files were removed (false with `--keep-stale` or when removal failed).
    pub removed: bool,
    /// Kept because `--keep-stale` asked for it (false when removal was tried and refused).
    pub kept_by_option: bool,
}

/// What a set of inputs came to.
#[derive(Clone, Debug, Default)]
pub struct Outcome {
    /// Conversions done, sorted by input.
    pub converted: Vec<Converted>,
    /// Inputs whose outputs were up to date.
    pub up_to_date: usize,
    /// Inputs that failed, sorted by input.
    pub failures: Vec<Failure>,
    /// Inputs not converted because the run is stopping.
    pub skipped: usize,
}

/// What a whole build did.
#[derive(Clone, Debug, Default)]
pub struct Summary {
    /// Inputs found.
    pub inputs: usize,
    /// Conversions and failures.
    pub outcome: Outcome,
    /// Outputs whose input is gone.
    pub stale: Vec<Stale>,
    /// Leftover temporary files of interrupted runs that were removed.
    pub temps_removed: usize,
    /// Wall time of the build in seconds.
    pub wall_seconds: f64,
    /// Worker threads used.
    pub jobs: usize,
}

impl Summary {
    /// True when nothing failed.
    pub fn ok(&self) -> bool {
        self.outcome.failures.is_empty()
    }

    /// Sum of the per-file conversion times in seconds.
    pub fn cpu_seconds(&self) -> f64 {
        // Folded from +0.0: an empty f64 `sum()` is -0.0, which prints as "-0.00".
        self.outcome
            .converted
            .iter()
            .fold(0.0, |sum, c| sum + c.report.seconds)
    }

    /// The closing lines: counts and times, then every failure with its error.
    pub fn lines(&self) -> Vec<String> {
        let o = &self.outcome;
        let removed = self.stale.iter().filter(|s| s.removed).count();
        let kept = self.stale.iter().filter(|s| s.kept_by_option).count();
        let refused = self.stale.len() - removed - kept;
        let mut head = if o.converted.is_empty() && o.failures.is_empty() {
            format!(
                "nothing to do: {} of {} outputs up to date",
                o.up_to_date, self.inputs
            )
        } else {
            format!(
                "built {}, up to date {}, failed {} of {} inputs in {:.2} s (sum of per-file times {:.2} s, {} job{})",
                o.converted.len(),
                o.up_to_date,
                o.failures.len(),
                self.inputs,
                self.wall_seconds,
                self.cpu_seconds(),
                self.jobs,
                if self.jobs == 1 { "" } else { "s" }
            )
        };
        if removed > 0 {
            head.push_str(&format!("; removed {removed} stale"));
        }
        if kept > 0 {
            head.push_str(&format!("; kept {kept} stale (--keep-stale)"));
        }
        if refused > 0 {
            head.push_str(&format!(
                "; kept {refused} stale (could not remove {}: see the warnings above)",
                if refused == 1 { "it" } else { "them" }
            ));
        }
        let mut lines = vec![head];
        if !o.failures.is_empty() {
            lines.push(format!("{} failed:", o.failures.len()));
            lines.extend(
                o.failures
                    .iter()
                    .map(|f| format!("  {}: {}", f.input, f.message)),
            );
        }
        lines
    }
}

/// The converter of one output root: its manifest, worker pool and log. `build` uses it once;
/// `watch` keeps it and feeds it the files that changed.
pub struct Builder<'a> {
    config: &'a Config,
    log: &'a Log,
    pool: rayon::ThreadPool,
    jobs: usize,
    manifest: Mutex<Manifest>,
    last_save: Mutex<Instant>,
    stop: Option<&'a AtomicBool>,
    test_stop: Option<TestStop>,
    outputs_done: AtomicUsize,
    saves_done: AtomicUsize,
}

/// An input's hash, its length, why it must be converted (None: up to date) and (of a bundle)
/// its clips with their hashes, or why it cannot be read.
type Decision = std::result::Result<(String, u64, Option<String>, Vec<ClipEntry>), String>;

/// Saves the manifest at most this often while converting.
const SAVE_EVERY: Duration = Duration::from_secs(1);

impl<'a> Builder<'a> {
    /// Creates the output root. Its manifest is read by [`Builder::lock`], which every batch
    /// of work starts with.
    pub fn new(config: &'a Config, log: &'a Log, jobs: Option<usize>) -> Result<Builder<'a>> {
        let root = &config.output_root;
        std::fs::create_dir_all(root).map_err(|e| PipelineError::Io {
            path: root.clone(),
            what: "cannot create the output root".into(),
            source: e.into(),
        })?;
        let jobs = jobs
            .filter(|&j| j > 0)
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(jobs)
            .build()
            .map_err(|e| PipelineError::Io {
                path: root.clone(),
                what: format!("cannot start {jobs} worker threads"),
                source: e.into(),
            })?;
        Ok(Builder {
            config,
            log,
            pool,
            jobs,
            manifest: Mutex::new(Manifest::default()),
            last_save: Mutex::new(Instant::now()),
            stop: None,
            test_stop: None,
            outputs_done: AtomicUsize::new(0),
            saves_done: AtomicUsize::new(0),
        })
    }

    /// Takes the lock of the output root (see [`super::lock`]), waiting for another process
    /// that holds it (saying so once) unless `wait` is false, then reads the manifest as that
    /// process left it. Everything that changes outputs or the manifest runs while the returned
    /// lock is held.
    pub fn lock(&self, wait: bool) -> Result<OutputLock> {
        let root = &self.config.output_root;
        let lock = OutputLock::acquire(root, wait, &|path| {
            self.log.always(&format!(
                "bvh2gltf: waiting for another bvh2gltf working on {} (it holds {})",
                self.config.output_written,
                path.display()
            ));
        })?;
        let (manifest, warning) = Manifest::load(root);
        if let Some(w) = warning {
            self.log.always(&format!("bvh2gltf: warning: {w}"));
        }
        if let Ok(mut m) = self.manifest.lock() {
            *m = manifest;
        }
        Ok(lock)
    }

    /// Sets a test hook that stops the process at a named point (see [`TestStop`]).
    pub fn test_stop(mut self, at: Option<TestStop>) -> Builder<'a> {
        if let Some(TestStop::MidWrite(n)) = at {
            MID_WRITE_AT.store(n, Ordering::SeqCst);
            bvh2gltf_convert::write::set_before_commit(stop_mid_write);
        }
        self.test_stop = at;
        self
    }

    /// Counts one manifest save, and stops the process if a [`TestStop::AfterSaves`] says so.
    fn saved(&self) {
        let n = self.saves_done.fetch_add(1, Ordering::SeqCst) + 1;
        if self.test_stop == Some(TestStop::AfterSaves(n)) {
            std::process::exit(TEST_STOP_EXIT);
        }
    }

    /// Makes [`Builder::update`] start no further conversion once `stop` is set (Ctrl-C in `watch`).
    pub fn stop_on(mut self, stop: &'a AtomicBool) -> Builder<'a> {
        self.stop = Some(stop);
        self
    }

    fn stopping(&self) -> bool {
        self.stop.is_some_and(|s| s.load(Ordering::Relaxed))
    }

    /// Worker threads.
    pub fn jobs(&self) -> usize {
        self.jobs
    }

    /// A copy of the manifest as it is now.
    pub fn manifest(&self) -> Manifest {
        self.with_manifest(Manifest::clone)
    }

    /// `f` of the manifest as it is now, read in place under its lock (a copy of every entry,
    /// each with its report, cost a build more than the reading); an empty one if the lock is
    /// poisoned, as [`Builder::manifest`] gives.
    fn with_manifest<R>(&self, f: impl FnOnce(&Manifest) -> R) -> R {
        match self.manifest.lock() {
            Ok(m) => f(&m),
            Err(_) => f(&Manifest::default()),
        }
    }

    /// Converts the inputs whose outputs are not up to date (all of them with `force`).
    /// `progress` shows a bar on a terminal; `on_failure` sees each failure when it happens.
    pub fn update(
        &self,
        inputs: &[Input],
        force: bool,
        progress: bool,
        on_failure: &(dyn Fn(&Failure) + Sync),
    ) -> Outcome {
        let config = self.config;
        // Hash every input and decide what to do; reading is cheap next to converting. (The
        // manifest is read in place: nothing records an output before the conversions start.)
        let decided: Vec<(usize, Decision)> = self.with_manifest(|snapshot| {
            self.pool.install(|| {
                inputs
                    .par_iter()
                    .enumerate()
                    .map(|(k, inp)| {
                        let decision = read_sha256(inp).map(|(sha, len, clips)| {
                            let entry = snapshot.entries.get(&inp.output);
                            let why = if force {
                                Some("--force".to_string())
                            } else {
                                manifest::staleness(
                                    entry,
                                    inp,
                                    &sha,
                                    config.format,
                                    &config.output_root,
                                )
                            };
                            // a bundle's inputs changed: say which
                            let why = match (why, entry) {
                                (Some(w), Some(e)) if inp.is_bundle() && w == "inputs changed" => {
                                    Some(manifest::clips_difference(&e.inputs, &clips))
                                }
                                (w, _) => w,
                            };
                            (sha, len, why, clips)
                        });
                        (k, decision)
                    })
                    .collect()
            })
        });
        let mut outcome = Outcome::default();
        let mut todo = Vec::new();
        for (k, d) in decided {
            let inp = &inputs[k];
            match d {
                Ok((_, _, None, _)) => {
                    outcome.up_to_date += 1;
                    self.log.detail(&format!("up to date {}", inp.name));
                }
                Ok((sha, len, Some(why), clips)) => todo.push((inp, sha, why, len, clips)),
                Err(message) => {
                    let f = Failure {
                        input: inp.name.clone(),
                        message,
                        input_sha256: None,
                    };
                    on_failure(&f);
                    outcome.failures.push(f);
                }
            }
        }
        // Largest first, so a big file does not start last and leave the other workers idle.
        todo.sort_by_key(|t| std::cmp::Reverse(t.3));
        if progress {
            self.log.begin(todo.len());
        }
        let results: Vec<Option<std::result::Result<Converted, Failure>>> =
            self.pool.install(|| {
                // One file per task: any idle worker can take the next file.
                todo.par_iter()
                    .with_max_len(1)
                    .map(|(inp, sha, why, _, clips)| {
                        if self.stopping() {
                            return None;
                        }
                        self.log.working_on(&inp.name);
                        let r = self.convert_one(inp, sha, why, clips);
                        self.log.step();
                        match &r {
                            Ok(c) => {
                                self.log.info(&converted_line(c));
                                for r in c.reports() {
                                    for w in &r.warnings {
                                        self.log.always(&format!("bvh2gltf: warning: {w}"));
                                    }
                                    self.log.detail(&format!("  {}", r.summary_line()));
                                }
                            }
                            Err(f) => on_failure(f),
                        }
                        Some(r)
                    })
                    .collect()
            });
        if progress {
            self.log.end();
        }
        for r in results {
            match r {
                Some(Ok(c)) => outcome.converted.push(c),
                Some(Err(f)) => outcome.failures.push(f),
                None => outcome.skipped += 1,
            }
        }
        outcome.converted.sort_by(|a, b| a.input.cmp(&b.input));
        outcome.failures.sort_by(|a, b| a.input.cmp(&b.input));
        outcome
    }

    /// Converts one input (or bundle, whose clips hashed to `clips`) whose bytes hashed to
    /// `sha`, and records it in the manifest.
    fn convert_one(
        &self,
        inp: &Input,
        sha: &str,
        why: &str,
        clips: &[ClipEntry],
    ) -> std::result::Result<Converted, Failure> {
        let root = &self.config.output_root;
        let fail = |message: String, sha: Option<&str>| Failure {
            input: inp.name.clone(),
            message,
            input_sha256: sha.map(str::to_string),
        };
        // The hash was taken before converting. Should the file change meanwhile (an editor
        // saving), the manifest holds the older bytes' hash, so the next build or event converts
        // it again: an output is never taken for up to date with bytes it was not made from.
        let files = inp.output_files(self.config.format);
        let mut full = Vec::with_capacity(files.len());
        for f in &files {
            full.push(paths::prepare(root, f).map_err(|m| fail(m, Some(sha)))?);
        }
        let main = full
            .first()
            .ok_or_else(|| fail("no output path".into(), Some(sha)))?;
        let reports = if inp.is_bundle() {
            let paths: Vec<std::path::PathBuf> = inp.clips.iter().map(|c| c.path.clone()).collect();
            let at = match (&self.config.file, inp.bundle_line) {
                (Some(f), Some(l)) => format!("{}:{l}: ", f.display()),
                _ => String::new(),
            };
            convert_files(&paths, main, &inp.settings)
                .map_err(|e| fail(format!("{at}{e}"), Some(sha)))?
        } else {
            vec![convert_file(&inp.path, main, &inp.settings)
                .map_err(|e| fail(e.to_string(), Some(sha)))?]
        };
        let report = reports
            .first()
            .cloned()
            .ok_or_else(|| fail("no clip converted".into(), Some(sha)))?;
        // The files written: the main one, and for `.gltf` the `.bin` it names (named after its
        // content, so read back from the `.gltf`).
        let mut written = vec![(inp.output.clone(), main.clone())];
        if self.config.format == bvh2gltf_convert::write::Format::Gltf {
            let bin = bvh2gltf_convert::write::bin_of_gltf(main)
                .ok_or_else(|| fail(format!("{} names no .bin beside it", main.display()), None))?;
            let name = bin
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let rel = match inp.output.rsplit_once('/') {
                Some((dir, _)) => format!("{dir}/{name}"),
                None => name,
            };
            written.push((rel, bin));
        }
        let mut hashes = std::collections::BTreeMap::new();
        for (f, p) in &written {
            let (sha, _) = manifest::sha256_file(p)
                .map_err(|e| fail(format!("cannot read back {}: {e}", p.display()), None))?;
            hashes.insert(f.clone(), sha);
        }
        // Files of the previous build of this output that are not part of it any more (an
        // older `.bin` the writer could not find through the old `.gltf`).
        // (only this output's file list is copied out of the manifest: copying all of it for
        // every converted file made a build of n files O(n^2))
        let previous: Vec<String> = self.with_manifest(|m| {
            m.entries
                .get(&inp.output)
                .map(|e| e.files.keys().cloned().collect())
                .unwrap_or_default()
        });
        for f in &previous {
            if !hashes.contains_key(f) {
                if let Ok(p) = paths::existing(root, f) {
                    let _ = std::fs::remove_file(p);
                }
            }
        }
        let entry = Entry {
            input: inp.name.clone(),
            input_sha256: sha.to_string(),
            settings: inp.settings_text.clone(),
            settings_sha256: manifest::sha256(inp.settings_text.as_bytes()),
            version: manifest::TOOL_VERSION.to_string(),
            files: hashes,
            report: if inp.is_bundle() {
                serde_json::to_value(&reports)
            } else {
                serde_json::to_value(&report)
            }
            .unwrap_or(serde_json::Value::Null),
            inputs: clips.to_vec(),
        };
        self.record(inp.output.clone(), Some(entry));
        Ok(Converted {
            input: inp.name.clone(),
            output: self.config.output_name(&inp.output),
            reason: why.to_string(),
            report,
            clips: if inp.is_bundle() { reports } else { Vec::new() },
        })
    }

    /// Sets (or with None drops) a manifest entry, saving the manifest when the last save is a second old.
    fn record(&self, key: String, entry: Option<Entry>) {
        let Ok(mut m) = self.manifest.lock() else {
            return;
        };
        let added = entry.is_some();
        match entry {
            Some(e) => m.entries.insert(key, e),
            None => m.entries.remove(&key),
        };
        let due = match self.test_stop {
            Some(TestStop::AfterSaves(_)) => true,
            Some(_) => false,
            None => self
                .last_save
                .lock()
                .map(|mut t| {
                    let due = t.elapsed() >= SAVE_EVERY;
                    if due {
                        *t = Instant::now();
                    }
                    due
                })
                .unwrap_or(false),
        };
        if due {
            match m.save(&self.config.output_root) {
                Ok(()) => self.saved(),
                Err(e) => self.log.always(&format!("bvh2gltf: warning: {e}")),
            }
        }
        if added {
            let n = self.outputs_done.fetch_add(1, Ordering::SeqCst) + 1;
            if self.test_stop == Some(TestStop::AfterOutputs(n)) {
                std::process::exit(TEST_STOP_EXIT);
            }
        }
    }

    /// Removes (or with `keep` only lists) the outputs whose manifest entries `gone` selects.
    pub fn remove_outputs(&self, gone: &dyn Fn(&str, &Entry) -> bool, keep: bool) -> Vec<Stale> {
        let root = &self.config.output_root;
        let selected: Vec<(String, Entry)> = self
            .manifest()
            .entries
            .into_iter()
            .filter(|(k, e)| gone(k, e))
            .collect();
        let mut out = Vec::new();
        for (key, entry) in selected {
            let mut removed = !keep;
            if !keep {
                for f in entry.files.keys() {
                    let result =
                        paths::existing(root, f).and_then(|p| match std::fs::remove_file(&p) {
                            Ok(()) => Ok(()),
                            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
                            Err(e) => Err(format!("cannot remove {}: {e}", p.display())),
                        });
                    match result {
                        Ok(()) => paths::remove_empty_parents(root, f),
                        Err(m) => {
                            removed = false;
                            self.log.always(&format!("bvh2gltf: warning: {m}"));
                        }
                    }
                }
                if removed {
                    self.record(key.clone(), None);
                    self.log.info(&format!(
                        "removed {} (its input {} is gone)",
                        self.config.output_name(&key),
                        entry.input
                    ));
                }
            } else {
                self.log.always(&format!(
                    "stale {} (its input {} is gone; kept by --keep-stale)",
                    self.config.output_name(&key),
                    entry.input
                ));
            }
            out.push(Stale {
                output: key,
                input: entry.input,
                removed,
                kept_by_option: keep,
            });
        }
        out
    }

    /// Removes the temporary files that an interrupted run (killed before its rename) left
    /// beside the outputs of this pipeline: those the manifest lists, those `plan` would write,
    /// and the manifest itself. Files of other tools, and of running processes, are left alone.
    pub fn remove_leftover_temps(&self, plan: &Plan) -> usize {
        let format = self.config.format;
        let mut outputs: BTreeSet<String> = BTreeSet::from([manifest::FILE_NAME.to_string()]);
        self.with_manifest(|m| {
            for e in m.entries.values() {
                outputs.extend(e.files.keys().cloned());
            }
        });
        for inp in plan
            .inputs
            .iter()
            .chain(&plan.clashing)
            .chain(&plan.bundles)
        {
            outputs.extend(inp.output_files(format));
        }
        outputs.extend(plan.bundle_outputs.iter().cloned());
        let removed = paths::remove_leftover_temps(&self.config.output_root, &outputs);
        for t in &removed {
            self.log.detail(&format!(
                "removed {} (left by an interrupted run)",
                t.display()
            ));
        }
        removed.len()
    }

    /// Writes the manifest now.
    pub fn save(&self) -> Result<()> {
        if let Ok(mut t) = self.last_save.lock() {
            *t = Instant::now();
        }
        self.with_manifest(|m| m.save(&self.config.output_root))?;
        self.saved();
        Ok(())
    }
}

/// Reads an input; returns the hash and length of its bytes. A bundle's hash is that of its
/// clips' ([`manifest::bundle_sha256`]), its length their sum, and its clips come with their
/// hashes.
pub fn read_sha256(inp: &Input) -> std::result::Result<(String, u64, Vec<ClipEntry>), String> {
    let one = |i: &Input| {
        manifest::sha256_file(&i.path).map_err(|e| format!("cannot read {}: {e}", i.path.display()))
    };
    if !inp.is_bundle() {
        return one(inp).map(|(sha, len)| (sha, len, Vec::new()));
    }
    let mut clips = Vec::with_capacity(inp.clips.len());
    let mut total = 0;
    for c in &inp.clips {
        let (sha, len) = one(c)?;
        total += len;
        clips.push(ClipEntry {
            input: c.name.clone(),
            input_sha256: sha,
            clip: c.clip_name(),
        });
    }
    Ok((manifest::bundle_sha256(&clips), total, clips))
}

/// The log line of one conversion.
pub fn converted_line(c: &Converted) -> String {
    let r = &c.report;
    if !c.clips.is_empty() {
        let clips: Vec<String> = c
            .clips
            .iter()
            .map(|r| {
                format!(
                    "{} {}/{} frames kept, error max {:.3}%",
                    r.name, r.kept_frames, r.frames, r.error.sampler.max_pct
                )
            })
            .collect();
        return format!(
            "built {} -> {} ({}): {} clip{} ({}), {} bytes, {:.3} s",
            c.input,
            c.output,
            c.reason,
            c.clips.len(),
            if c.clips.len() == 1 { "" } else { "s" },
            clips.join("; "),
            r.bytes,
            r.seconds
        );
    }
    format!(
        "built {} -> {} ({}): {}/{} frames kept, {} bytes, error max {:.3}% of height, {:.3} s",
        c.input,
        c.output,
        c.reason,
        r.kept_frames,
        r.frames,
        r.bytes,
        r.error.sampler.max_pct,
        r.seconds
    )
}

/// Runs a whole build: finds the inputs, converts what is not up to date, handles outputs whose
/// input is gone, and saves the manifest.
/// The output root is locked for the whole build ([`Builder::lock`]).
pub fn build(config: &Config, opts: &BuildOptions, log: &Log) -> Result<Summary> {
    let builder = Builder::new(config, log, opts.jobs)?.test_stop(opts.test_stop);
    let _lock = builder.lock(!opts.no_wait)?;
    build_with(&builder, opts)
}

/// [`build`] with an existing [`Builder`] whose lock the caller holds (the first step of `watch`).
pub fn build_with(builder: &Builder, opts: &BuildOptions) -> Result<Summary> {
    let (config, log) = (builder.config, builder.log);
    let start = Instant::now();
    let plan = inputs::discover(config);
    let temps_removed = builder.remove_leftover_temps(&plan);
    let report_failure = |f: &Failure| log.always(&format!("FAILED {}: {}", f.input, f.message));
    let mut outcome = builder.update(&plan.jobs(), opts.force, true, &report_failure);
    for (input, message) in &plan.problems {
        let f = Failure {
            input: input.clone(),
            message: message.clone(),
            input_sha256: None,
        };
        report_failure(&f);
        outcome.failures.push(f);
    }
    outcome.failures.sort_by(|a, b| a.input.cmp(&b.input));
    // Stale: no input of the plan claims the output. The outputs of inputs that exist but have
    // a problem (two inputs writing one output, a folder that cannot be read) are kept.
    let stale = builder.remove_outputs(&|key, e| !plan.claims(key, &e.input), opts.keep_stale);
    builder.save()?;
    Ok(Summary {
        inputs: plan.inputs.len() + plan.bundles.len() + plan.problems.len(),
        outcome,
        stale,
        temps_removed,
        wall_seconds: start.elapsed().as_secs_f64(),
        jobs: builder.jobs(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_summary_without_conversions_sums_zero_seconds() {
        let s = Summary {
            inputs: 1,
            outcome: Outcome {
                failures: vec![Failure {
                    input: "in/x.bvh".into(),
                    message: "bad".into(),
                    input_sha256: None,
                }],
                ..Outcome::default()
            },
            jobs: 1,
            ..Summary::default()
        };
        assert!(s.cpu_seconds() == 0.0 && s.cpu_seconds().is_sign_positive());
        assert!(
            s.lines()[0].contains("(sum of per-file times 0.00 s, 1 job)"),
            "{}",
            s.lines()[0]
        );
    }
}
