//! `watch`: an initial build, then re-conversion as input files are created, changed, renamed or
//! deleted, until Ctrl-C.
//!
//! Events come from `notify` through `notify-debouncer-full` (which pairs the two halves of a
//! rename). A created or changed input is converted only once it has settled: its size and
//! modification time unchanged for the settle time (300 ms by default), so a file that an editor
//! is still writing is not read half-way. If it still fails (say the writer paused longer than
//! that), the error is printed once for those bytes, and the file is retried when it changes
//! again. A deleted input's output is removed; a rename is a removal plus a new input (the
//! animation is named after the file, so the new name is converted again). A new folder is
//! searched for inputs. Nothing here ever ends the loop but the stop flag.
//!
//! A symbolic link that is an input is followed: its target is looked at every tick (events
//! name the link, not the target, which may lie outside the roots). The configuration file is
//! looked at every tick too: once a change has settled and the file still loads, the watch
//! starts over with the new settings (its build converts exactly what they change); a bad edit
//! is reported once and the settings in force stay.
//!
//! Before settled files are converted, the input roots are searched again ([`inputs::discover`])
//! and an input whose output another existing input also writes (`walk.bvh` and `walk.BVH`) is
//! not converted, exactly as `build` refuses it: it is reported once, and looked at again when
//! something is removed (the other input may be gone then).
//!
//! An input that a `[[bundle]]` lists is never converted on its own: with every batch of work the
//! bundles are looked at again (a clip changed, added by a glob or removed), and those not up to
//! date are rebuilt as a whole.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Mutex};
use std::time::{Duration, Instant, SystemTime};

use notify_debouncer_full::notify::event::{ModifyKind, RenameMode};
use notify_debouncer_full::notify::{EventKind, RecursiveMode};
use notify_debouncer_full::{new_debouncer, DebounceEventResult, DebouncedEvent};

use super::build::{build_with, BuildOptions, Builder, Failure};
use super::config::{Config, DEFAULT_PATH};
use super::inputs::{self, Input, Plan};
use super::log::{shown, Log};
use super::manifest::Manifest;
use super::{PipelineError, Result};

/// Options of `watch`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WatchOptions {
    /// Worker threads (None: one per core).
    pub jobs: Option<usize>,
    /// How long a file must stay unchanged (size and modification time) before it is converted.
    pub settle: Duration,
}

impl Default for WatchOptions {
    fn default() -> WatchOptions {
        WatchOptions {
            jobs: None,
            settle: Duration::from_millis(300),
        }
    }
}

/// How often the loop wakes to look at settling files and the stop flag.
const TICK: Duration = Duration::from_millis(50);

/// Debounce time of the event stream.
const DEBOUNCE: Duration = Duration::from_millis(100);

/// An input root as the watcher sees it: resolved, so event paths can be mapped back.
struct WatchedRoot {
    index: usize,
    real: PathBuf,
}

/// A file waiting to settle.
struct Settling {
    root: usize,
    rel: String,
    seen: (u64, Option<SystemTime>),
    since: Instant,
}

/// The watcher's state between events.
struct State<'a> {
    config: &'a Config,
    log: &'a Log,
    roots: Vec<WatchedRoot>,
    real_output: Option<PathBuf>,
    settling: BTreeMap<PathBuf, Settling>,
    /// Inputs not converted because another input writes the same output, by event path.
    blocked: BTreeSet<PathBuf>,
    /// What the failure last printed for each input was about: the hash of the bytes that
    /// failed, or (when there is none) the message.
    reported: Mutex<HashMap<String, String>>,
    /// Inputs that are symbolic links, by event path, with what their target was last seen as:
    /// events name the link, not its target, so targets are looked at every tick.
    links: BTreeMap<PathBuf, Option<(u64, Option<SystemTime>)>>,
}

/// Size and modification time of a file, following links (None when it cannot be read).
fn file_state(path: &Path) -> Option<(u64, Option<SystemTime>)> {
    std::fs::metadata(path)
        .ok()
        .map(|m| (m.len(), m.modified().ok()))
}

/// True when `path` is a symbolic link.
fn is_link(path: &Path) -> bool {
    std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink())
}

/// What a failure is about, to print it once: the bytes that failed, or else its message.
fn fingerprint(f: &Failure) -> String {
    f.input_sha256
        .clone()
        .unwrap_or_else(|| format!("message: {}", f.message))
}

/// Why `inp` must not be converted, as `build` would refuse it: another existing input writes
/// the same output (a clash [`inputs::discover`] found), or the manifest has the output as built
/// from another input that still exists and still writes it.
fn clash(config: &Config, plan: &Plan, manifest: &Manifest, inp: &Input) -> Option<String> {
    if let Some(m) = plan.problem(&inp.name) {
        return Some(m.to_string());
    }
    let owner = &manifest.entries.get(&inp.output)?.input;
    (owner != &inp.name && plan.writes(owner, &inp.output)).then(|| {
        format!(
            "{} is the output of {owner}, which still exists; rename one or exclude it",
            config.output_name(&inp.output)
        )
    })
}

impl State<'_> {
    /// Which root and relative path an event path is in, unless it is to be ignored.
    fn locate(&self, path: &Path) -> Option<(usize, String)> {
        if self
            .real_output
            .as_deref()
            .is_some_and(|o| path.starts_with(o))
        {
            return None;
        }
        let root = self.roots.iter().find(|r| path.starts_with(&r.real))?;
        let rel = path.strip_prefix(&root.real).ok()?;
        if rel.iter().any(inputs::hidden) {
            return None;
        }
        // Below a symbolic link to a folder: `build` does not follow those, so neither does watch.
        let mut dir = root.real.clone();
        let parents = rel.parent().into_iter().flat_map(Path::iter);
        for part in parents {
            dir.push(part);
            if std::fs::symlink_metadata(&dir).is_ok_and(|m| m.file_type().is_symlink()) {
                return None;
            }
        }
        Some((root.index, inputs::rel_string(rel).ok()?))
    }

    /// Takes in one changed path; returns true when something may have been removed.
    fn touch(&mut self, path: &Path) -> bool {
        let Some((root, rel)) = self.locate(path) else {
            return false;
        };
        match std::fs::metadata(path) {
            Err(_) => {
                self.settling.remove(path);
                true
            }
            Ok(m) if m.is_dir() => {
                // A folder created or moved in: everything below it is new.
                for e in walkdir::WalkDir::new(path)
                    .into_iter()
                    .filter_entry(|e| e.depth() == 0 || !inputs::hidden(e.file_name()))
                    .filter_map(|e| e.ok())
                    .filter(|e| e.path().is_file())
                {
                    self.touch(e.path());
                }
                true
            }
            Ok(m) => {
                if self.config.is_input(&rel) {
                    if is_link(path) {
                        self.links
                            .insert(path.to_path_buf(), Some((m.len(), m.modified().ok())));
                    }
                    let seen = (m.len(), m.modified().ok());
                    let s = self.settling.entry(path.to_path_buf()).or_insert(Settling {
                        root,
                        rel,
                        seen,
                        since: Instant::now(),
                    });
                    if s.seen != seen {
                        s.seen = seen;
                        s.since = Instant::now();
                    }
                }
                false
            }
        }
    }

    /// The files that have not changed for the settle time (taken out of the settling set).
    fn settled(&mut self, settle: Duration) -> Vec<Input> {
        let mut ready = Vec::new();
        let now = Instant::now();
        self.settling.retain(|path, s| {
            let Ok(m) = std::fs::metadata(path) else {
                return false;
            };
            let seen = (m.len(), m.modified().ok());
            if seen != s.seen {
                s.seen = seen;
                s.since = now;
                return true;
            }
            if now.duration_since(s.since) >= settle {
                ready.push(inputs::input_at(self.config, s.root, &s.rel));
                return false;
            }
            true
        });
        ready
    }

    /// Takes in a batch of events (printing renames); returns true when something may have been removed.
    fn take(&mut self, events: &[DebouncedEvent]) -> bool {
        let mut maybe_removed = false;
        for ev in events {
            // Reads (ours included: hashing and converting open the files) change nothing.
            if matches!(ev.kind, EventKind::Access(_)) {
                continue;
            }
            self.log
                .detail(&format!("event {:?} {:?}", ev.kind, ev.paths));
            if let (EventKind::Modify(ModifyKind::Name(RenameMode::Both)), [from, to]) =
                (ev.kind, ev.paths.as_slice())
            {
                let name = |p: &Path| {
                    self.locate(p)
                        .map(|(root, rel)| inputs::input_at(self.config, root, &rel).name)
                };
                if let (Some(a), Some(b)) = (name(from), name(to)) {
                    self.log.info(&format!("renamed {a} -> {b}"));
                }
            }
            for p in &ev.paths {
                maybe_removed |= self.touch(p);
            }
        }
        maybe_removed
    }

    /// Prints a failure unless the same bytes (or, without bytes, the same message) already
    /// failed and were reported.
    fn report(&self, f: &Failure) {
        let Ok(mut seen) = self.reported.lock() else {
            return;
        };
        let print = fingerprint(f);
        if seen.get(&f.input) != Some(&print) {
            seen.insert(f.input.clone(), print);
            self.log
                .always(&format!("FAILED {}: {}", f.input, f.message));
        }
    }

    /// False while a clip of `bundle` has not settled (it waits for it), and when the bundle
    /// already failed on the clips it has now (their hash is what was reported).
    fn worth_trying(&self, bundle: &Input) -> bool {
        let settling = bundle.clips.iter().any(|c| {
            self.event_path(c)
                .is_some_and(|p| self.settling.contains_key(&p))
        });
        if settling {
            return false;
        }
        let Ok(seen) = self.reported.lock() else {
            return true;
        };
        match (seen.get(&bundle.name), super::build::read_sha256(bundle)) {
            (Some(printed), Ok((sha, _, _))) => printed != &sha,
            _ => true,
        }
    }

    /// The path events name an input by (below the resolved root).
    fn event_path(&self, inp: &Input) -> Option<PathBuf> {
        self.roots
            .iter()
            .find(|r| r.index == inp.root)
            .map(|r| r.real.join(&inp.rel))
    }

    /// Holds back (and reports) the settled inputs that another input's output clashes with;
    /// returns the others.
    fn refuse_clashes(&mut self, ready: Vec<Input>, manifest: &Manifest) -> Vec<Input> {
        let plan = inputs::discover(self.config);
        let mut ok = Vec::with_capacity(ready.len());
        for inp in ready {
            let at = self.event_path(&inp);
            match clash(self.config, &plan, manifest, &inp) {
                Some(message) => {
                    self.report(&Failure {
                        input: inp.name.clone(),
                        message,
                        input_sha256: None,
                    });
                    self.blocked.extend(at);
                }
                None => {
                    if let Some(p) = at {
                        self.blocked.remove(&p);
                    }
                    ok.push(inp);
                }
            }
        }
        ok
    }

    /// Takes in the symbolic-link inputs whose target changed since the last look; returns true
    /// when one may have been removed.
    fn poll_links(&mut self) -> bool {
        let mut changed = Vec::new();
        for (path, seen) in self.links.iter_mut() {
            let now = file_state(path);
            if now != *seen {
                *seen = now;
                changed.push(path.clone());
            }
        }
        let mut maybe_removed = false;
        for path in changed {
            if !is_link(&path) {
                self.links.remove(&path);
            }
            maybe_removed |= self.touch(&path);
        }
        maybe_removed
    }

    /// Puts the held-back inputs that still exist back to settle (something was removed: the
    /// input they clashed with may be gone).
    fn retry_blocked(&mut self) {
        for p in std::mem::take(&mut self.blocked) {
            if p.is_file() {
                self.touch(&p);
            }
        }
    }
}

/// Builds, then watches the input roots until `stop` is set. When the configuration file
/// changes and still loads, starts over with the new settings (a build converts what they
/// change); a bad edit is reported and the settings in force stay.
pub fn watch(config: &Config, opts: &WatchOptions, log: &Log, stop: &AtomicBool) -> Result<()> {
    let mut current = watch_with(config, opts, log, stop)?;
    while let Some(next) = current {
        log.always(&format!(
            "bvh2gltf: {} changed: reloaded; building what the new settings change",
            shown(&next.describe())
        ));
        current = watch_with(&next, opts, log, stop)?;
    }
    Ok(())
}

/// The configuration file a watch reloads, and what it was when last looked at.
struct ConfigFile {
    path: PathBuf,
    explicit: bool,
    seen: Option<(u64, Option<SystemTime>)>,
    text: Option<Vec<u8>>,
    changed_at: Option<Instant>,
}

impl ConfigFile {
    fn new(config: &Config) -> ConfigFile {
        let path = config
            .file
            .clone()
            .unwrap_or_else(|| PathBuf::from(DEFAULT_PATH));
        ConfigFile {
            seen: file_state(&path),
            text: std::fs::read(&path).ok(),
            explicit: config.file.is_some() && path != Path::new(DEFAULT_PATH),
            path,
            changed_at: None,
        }
    }

    /// The new configuration once the file has changed and settled (its bytes differ from
    /// those in force); None otherwise, and when the new text does not load (said on the log).
    fn reload(&mut self, settle: Duration, log: &Log) -> Option<Config> {
        let now = file_state(&self.path);
        if now != self.seen {
            self.seen = now;
            self.changed_at = Some(Instant::now());
        }
        if self.changed_at.is_none_or(|t| t.elapsed() < settle) {
            return None;
        }
        self.changed_at = None;
        let text = std::fs::read(&self.path).ok();
        if text == self.text {
            return None;
        }
        self.text = text;
        let explicit = (self.explicit || self.text.is_some()).then_some(self.path.as_path());
        match Config::load(explicit) {
            Ok(c) => Some(c),
            Err(e) => {
                log.always(&format!(
                    "bvh2gltf: error: {e}; going on with the settings in force (fix the file and save it again)"
                ));
                None
            }
        }
    }
}

/// One watch with one configuration: Ok(None) when stopped, Ok(Some(new)) when the
/// configuration file changed to `new`.
fn watch_with(
    config: &Config,
    opts: &WatchOptions,
    log: &Log,
    stop: &AtomicBool,
) -> Result<Option<Config>> {
    let mut config_file = ConfigFile::new(config);
    let builder = Builder::new(config, log, opts.jobs)?.stop_on(stop);
    let lock = builder.lock(true)?;
    let summary = build_with(&builder, &BuildOptions::default())?;
    drop(lock);
    for line in summary.lines() {
        log.always(&line);
    }

    let (tx, rx) = mpsc::channel::<DebounceEventResult>();
    let mut debouncer =
        new_debouncer(DEBOUNCE, None, tx).map_err(|e| PipelineError::Watch(e.to_string()))?;
    let mut roots = Vec::new();
    for (index, r) in config.roots.iter().enumerate() {
        let real = r.path.canonicalize().map_err(|e| PipelineError::Io {
            path: r.path.clone(),
            what: "cannot resolve the input root".into(),
            source: e.into(),
        })?;
        debouncer
            .watch(&real, RecursiveMode::Recursive)
            .map_err(|e| PipelineError::Watch(format!("{}: {e}", r.path.display())))?;
        roots.push(WatchedRoot { index, real });
    }
    let mut state = State {
        config,
        log,
        roots,
        real_output: config.output_root.canonicalize().ok(),
        settling: BTreeMap::new(),
        blocked: BTreeSet::new(),
        reported: Mutex::new(HashMap::new()),
        links: BTreeMap::new(),
    };
    for inp in inputs::discover(config).inputs {
        if let Some(p) = state.event_path(&inp).filter(|p| is_link(p)) {
            state.links.insert(p.clone(), file_state(&p));
        }
    }
    if let Ok(mut seen) = state.reported.lock() {
        for f in &summary.outcome.failures {
            seen.insert(f.input.clone(), fingerprint(f));
        }
    }
    // The initial build refused these; they are looked at again when something is removed.
    for inp in inputs::discover(config).clashing {
        if let Some(p) = state.event_path(&inp) {
            state.blocked.insert(p);
        }
    }
    let names: Vec<&str> = config.roots.iter().map(|r| r.written.as_str()).collect();
    log.always(&format!(
        "watching {} -> {} (Ctrl-C stops)",
        names.join(", "),
        config.output_written
    ));

    while !stop.load(Ordering::Relaxed) {
        let mut maybe_removed = false;
        match rx.recv_timeout(TICK) {
            Ok(Ok(events)) => maybe_removed = state.take(&events),
            Ok(Err(errors)) => {
                for e in errors {
                    log.always(&format!("bvh2gltf: warning: file watcher: {e}"));
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                return Err(PipelineError::Watch("the event stream ended".into()));
            }
        }
        if let Some(next) = config_file.reload(opts.settle, log) {
            return Ok(Some(next));
        }
        maybe_removed |= state.poll_links();
        let ready = state.settled(opts.settle);
        let convert = !ready.is_empty() && !stop.load(Ordering::Relaxed);
        if !(maybe_removed || convert) {
            continue;
        }
        // One batch of work under the output root's lock, on the manifest as it is now (a
        // `build` may have run meanwhile); an idle watcher holds no lock.
        let _lock = builder.lock(true)?;
        let mut changed = false;
        if maybe_removed {
            let base = &config.base_dir;
            // a bundle's output follows its clips below, not one input file
            let stale = builder.remove_outputs(
                &|_, e| e.inputs.is_empty() && !base.join(&e.input).is_file(),
                false,
            );
            changed |= !stale.is_empty();
            state.retry_blocked();
        }
        {
            let plan = inputs::discover(config);
            // clips of a bundle are built with it, not on their own
            let ready: Vec<Input> = ready
                .into_iter()
                .filter(|i| {
                    plan.inputs
                        .iter()
                        .chain(&plan.clashing)
                        .any(|p| p.name == i.name)
                })
                .collect();
            let mut jobs = state.refuse_clashes(ready, &builder.manifest());
            // a bundle that failed on these very clips is not tried again until one changes
            jobs.extend(
                plan.bundles
                    .iter()
                    .filter(|b| state.worth_trying(b))
                    .cloned(),
            );
            for (name, message) in plan
                .problems
                .iter()
                .filter(|(n, _)| n.starts_with("[[bundle]] "))
            {
                state.report(&Failure {
                    input: name.clone(),
                    message: message.clone(),
                    input_sha256: None,
                });
            }
            let outcome = builder.update(&jobs, false, false, &|f| state.report(f));
            if let Ok(mut seen) = state.reported.lock() {
                for c in &outcome.converted {
                    seen.remove(&c.input);
                }
            }
            changed |= !outcome.converted.is_empty();
        }
        if changed {
            if let Err(e) = builder.save() {
                log.always(&format!("bvh2gltf: warning: {e}"));
            }
        }
    }
    log.always("stopped watching");
    Ok(None)
}
