//! Command-line interface: argument definitions (clap) and the commands' output.
//!
//! Exit codes: 0 success, 1 the work failed (bad input, write error), 2 usage error.

use std::io::Write;
use std::path::PathBuf;

use clap::{Parser, Subcommand, ValueEnum};

use bvh2gltf_bvh::fk as skeleton;
use bvh2gltf_bvh::Bvh;
use bvh2gltf_convert::convert;
use bvh2gltf_convert::features::{Detector, FeatureSettings};
use bvh2gltf_convert::keys::Space;
use bvh2gltf_convert::settings::parse_non_negative;
use bvh2gltf_convert::units::{auto_scale, ScaleSetting};
use bvh2gltf_convert::{Settings, SettingsPatch};
use bvh2gltf_pipeline::log::shown;

const EXAMPLES: &str = "\
Examples:
  bvh2gltf convert samples/walk.bvh -o out/walk.glb
  bvh2gltf convert mocap.bvh -o mocap.gltf --keys all --scale 0.01 --report json
  bvh2gltf convert mocap.bvh -o mocap.glb --threshold 40 --detector paper
  bvh2gltf convert zup.bvh -o zup.glb --up z
  bvh2gltf info samples/walk.bvh
  bvh2gltf report samples/walk.bvh -o walk.html
  bvh2gltf build                       # pipeline.toml: samples/ -> out/
  bvh2gltf check --junit out/check.xml";

/// Convert motion-capture BVH files into glTF 2.0 skeleton animations.
#[derive(Debug, Parser)]
#[command(name = "bvh2gltf", version, about, after_help = EXAMPLES)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Convert a BVH file to .glb (or .gltf + .bin when OUTPUT ends in .gltf); several clips of one skeleton go into one file, one animation each.
    #[command(after_help = "Examples:
  bvh2gltf convert walk.bvh -o walk.glb
  bvh2gltf convert walk.bvh -o walk.glb --threshold 40 --ik-targets
  bvh2gltf convert walk.bvh -o walk.gltf --keys all --scale 0.01 --report json
  bvh2gltf convert idle.bvh walk.bvh run.bvh -o hero.glb --keys bounded")]
    Convert(ConvertArgs),
    /// Measure removed frames and restoration error per threshold and detector (the paper's Tables 1 and 2), and bytes and error of bounded keys per tolerance.
    #[command(after_help = "Examples:
  bvh2gltf sweep ../shared/corpus --thresholds 10,20,30,40,50,60,70,80,90
  bvh2gltf sweep samples --detectors angle --spaces world,root --csv sweep.csv --svg sweep.svg
  bvh2gltf sweep ../shared/corpus --tolerances 0.03%,0.1%,0.5% --compress none,meshopt")]
    Sweep(SweepArgs),
    /// Convert one BVH file and write a self-contained HTML page showing what was kept: trajectories, error over time, worst poses.
    #[command(after_help = "Examples:
  bvh2gltf report walk.bvh -o walk.html
  bvh2gltf report walk.bvh -o walk.html --keys bounded --tolerance 0.5% --glb walk.glb
  bvh2gltf report walk.bvh -o walk.html --ik-targets

The conversion takes the same settings as `convert`; the preview mesh is on (--glb writes the
converted file the page describes).")]
    Report(ReportArgs),
    /// Show a BVH file's skeleton tree, channels, frames, frame rate and detected units.
    #[command(after_help = "Examples:
  bvh2gltf info walk.bvh
  bvh2gltf info walk.bvh --json")]
    Info(InfoArgs),
    /// Convert every input of pipeline.toml whose output is out of date, in parallel.
    #[command(after_help = "Examples:
  bvh2gltf build
  bvh2gltf build --config assets/pipeline.toml --jobs 4
  bvh2gltf build --force --verbose

Exit codes: 0 every input converted or up to date; 1 an input failed (all others are still
built, and the summary lists every failure); 2 usage or configuration error, or --no-wait while
another bvh2gltf holds the output root.")]
    Build(BuildArgs),
    /// Build, then re-convert inputs as they are created, changed, renamed or deleted (Ctrl-C stops).
    #[command(after_help = "Examples:
  bvh2gltf watch
  bvh2gltf watch --config assets/pipeline.toml --settle-ms 500

Exit codes: 0 stopped by Ctrl-C (or SIGTERM); 1 the watcher failed; 2 usage or configuration error.")]
    Watch(WatchArgs),
    /// CI gate: every output exists, is up to date, is valid glTF and is within the budgets of pipeline.toml.
    #[command(after_help = "Examples:
  bvh2gltf check
  bvh2gltf check --junit out/check.xml --json out/check.json
  bvh2gltf check --json - --quiet

Exit codes: 0 every asset passed; 1 an asset failed a check; 2 usage or configuration error.")]
    Check(CheckArgs),
}

/// Report formats for `convert`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ReportFormat {
    /// One JSON object on stdout.
    Json,
    /// One human-readable line on stderr (the default).
    Text,
}

/// Arguments of `convert`.
#[derive(Debug, clap::Args)]
pub struct ConvertArgs {
    /// The BVH file to convert; several files (clips of one skeleton) go into one output, one
    /// animation per clip named by its file stem.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output file: .glb (binary) or .gltf (JSON + .bin beside it). Default: INPUT with .glb
    /// (required with several inputs).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// The conversion settings.
    #[command(flatten)]
    pub settings: SettingsPatch,
    /// Print the conversion report: 'json' (one object on stdout) or 'text' (one line on stderr).
    #[arg(long, value_enum, default_value = "text")]
    pub report: ReportFormat,
    /// Threads the conversion may use [default: one per core]; the output does not depend on it.
    #[arg(long, short = 'j', value_name = "N", value_parser = clap::value_parser!(u16).range(1..))]
    pub jobs: Option<u16>,
}

/// Arguments of `report`.
#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    /// The BVH file to convert and report on.
    pub input: PathBuf,
    /// The HTML page to write. Default: INPUT with .html.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Also write the converted file the page describes (.glb, or .gltf + .bin).
    #[arg(long, value_name = "FILE")]
    pub glb: Option<PathBuf>,
    /// The conversion settings (as for `convert`; the preview mesh is on).
    #[command(flatten)]
    pub settings: SettingsPatch,
}

/// Arguments of `sweep`.
#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    /// BVH files or folders (searched recursively for .bvh).
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Thresholds in degrees, comma-separated [default: 10,20,...,90, unless only --tolerances
    /// is given].
    #[arg(
        long,
        value_delimiter = ',',
        value_parser = parse_non_negative,
        allow_hyphen_values = true
    )]
    pub thresholds: Option<Vec<f64>>,
    /// Tolerances of bounded keys, comma-separated (0.03%,0.1%,0.5% or lengths such as 2mm):
    /// adds the bounded table (bytes, keys, measured error per tolerance).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub tolerances: Vec<bvh2gltf_convert::settings::Tolerance>,
    /// Storages for the bounded table, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "none")]
    pub compress: Vec<bvh2gltf_convert::settings::Compress>,
    /// How hard the bounded table's fits work for fewer keys: best, balanced or fast, as for
    /// convert.
    #[arg(long, value_enum, default_value = "best")]
    pub effort: bvh2gltf_convert::settings::Effort,
    /// Write every per-file figure of the bounded table as CSV.
    #[arg(long)]
    pub bounded_csv: Option<PathBuf>,
    /// Detectors, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "paper,angle,angle-since-key"
    )]
    pub detectors: Vec<Detector>,
    /// Trajectory spaces, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "world")]
    pub spaces: Vec<Space>,
    /// Output units per BVH unit ('auto' or a factor); only the cm figures depend on it.
    #[arg(long, default_value = "auto")]
    pub scale: ScaleSetting,
    /// Slowest motion the angle detectors look at, as a fraction of the skeleton height per frame.
    #[arg(long, default_value_t = FeatureSettings::default().speed_floor, value_parser = parse_non_negative, allow_hyphen_values = true)]
    pub speed_floor: f64,
    /// Write every per-file figure as CSV.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Draw mean error against removed frames as an SVG chart.
    #[arg(long)]
    pub svg: Option<PathBuf>,
}

/// Arguments of `info`.
#[derive(Debug, clap::Args)]
pub struct InfoArgs {
    /// The BVH file to describe.
    pub input: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Reject lines after the declared frames instead of ignoring them with a warning.
    #[arg(long)]
    pub strict: bool,
    /// The source's up axis (for the position-channel convention's floor test).
    #[arg(long, value_enum, default_value = "y")]
    pub up: bvh2gltf_convert::units::UpAxis,
}

/// Options every pipeline command takes.
#[derive(Debug, clap::Args)]
pub struct PipelineArgs {
    /// The pipeline configuration [default: pipeline.toml here; built-in defaults when it is absent].
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Worker threads [default: one per core].
    #[arg(long, short = 'j', value_name = "N", value_parser = clap::value_parser!(u16).range(1..))]
    pub jobs: Option<u16>,
    /// Print only failures, warnings and the summary.
    #[arg(long, short, conflicts_with = "verbose")]
    pub quiet: bool,
    /// Print every file, up to date or not, with its full report (and no progress bar).
    #[arg(long, short)]
    pub verbose: bool,
}

impl PipelineArgs {
    fn log(&self) -> bvh2gltf_pipeline::log::Log {
        use bvh2gltf_pipeline::log::{Log, Verbosity};
        use std::io::IsTerminal;
        let v = if self.quiet {
            Verbosity::Quiet
        } else if self.verbose {
            Verbosity::Verbose
        } else {
            Verbosity::Normal
        };
        Log::new(v, std::io::stderr().is_terminal())
    }

    fn jobs(&self) -> Option<usize> {
        self.jobs.map(usize::from)
    }

    /// Loads the configuration, saying once when the built-in defaults are used.
    fn config(
        &self,
        log: &bvh2gltf_pipeline::log::Log,
    ) -> Result<bvh2gltf_pipeline::config::Config, i32> {
        let c = bvh2gltf_pipeline::config::Config::load(self.config.as_deref())
            .map_err(pipeline_error)?;
        if let Some(n) = c.defaults_notice() {
            log.always(&format!("bvh2gltf: {n}"));
        }
        Ok(c)
    }
}

/// Arguments of `build`.
#[derive(Debug, clap::Args)]
pub struct BuildArgs {
    /// Configuration, jobs, verbosity.
    #[command(flatten)]
    pub common: PipelineArgs,
    /// Convert every input, even when its output is up to date.
    #[arg(long)]
    pub force: bool,
    /// Keep (and list) outputs whose input is gone instead of removing them.
    #[arg(long)]
    pub keep_stale: bool,
    /// Fail (exit 2) instead of waiting when another bvh2gltf is working on the output root.
    #[arg(long)]
    pub no_wait: bool,
    /// Also write an HTML page with a row per asset linking to a report of each (FILE.reports/ beside it).
    #[arg(long, value_name = "FILE")]
    pub html: Option<PathBuf>,
}

/// Arguments of `watch`.
#[derive(Debug, clap::Args)]
pub struct WatchArgs {
    /// Configuration, jobs, verbosity.
    #[command(flatten)]
    pub common: PipelineArgs,
    /// Milliseconds a changed file must stay unchanged (size and modification time) before it is converted.
    #[arg(long, value_name = "MS", default_value_t = 300)]
    pub settle_ms: u64,
}

/// Arguments of `check`.
#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// Configuration, jobs, verbosity.
    #[command(flatten)]
    pub common: PipelineArgs,
    /// Write every figure and verdict as JSON to FILE ('-' for stdout, which then holds only the JSON).
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Write a JUnit XML report (one testcase per asset) to FILE.
    #[arg(long, value_name = "FILE")]
    pub junit: Option<PathBuf>,
    /// Also write an HTML page with a row per asset and its verdict, linking to a report of each (FILE.reports/ beside it).
    #[arg(long, value_name = "FILE")]
    pub html: Option<PathBuf>,
}

/// The environment variable of the test hook that stops `build` at a named point
/// ([`bvh2gltf_pipeline::build::TestStop`]: `outputs:N`, `saves:N`, `mid-write:N`). Read here only.
const TEST_STOP_ENV: &str = "BVH2GLTF_TEST_STOP";

/// Prints a pipeline error; returns its exit code (2 for configuration errors, 1 otherwise).
fn pipeline_error(e: bvh2gltf_pipeline::PipelineError) -> i32 {
    match &e {
        // one line per configuration error, in file order
        bvh2gltf_pipeline::PipelineError::ConfigErrors(list) => {
            for one in list {
                eprintln!("bvh2gltf: error: {}", shown(&one.to_string()));
            }
        }
        _ => eprintln!("bvh2gltf: error: {}", shown(&e.to_string())),
    }
    if e.is_usage() {
        2
    } else {
        1
    }
}

fn run_build(a: BuildArgs) -> i32 {
    let log = a.common.log();
    let config = match a.common.config(&log) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let test_stop = match std::env::var(TEST_STOP_ENV) {
        Ok(v) => match v.parse() {
            Ok(t) => Some(t),
            Err(m) => {
                eprintln!("bvh2gltf: error: {TEST_STOP_ENV}: {m}");
                return 2;
            }
        },
        Err(_) => None,
    };
    let opts = bvh2gltf_pipeline::build::BuildOptions {
        jobs: a.common.jobs(),
        force: a.force,
        keep_stale: a.keep_stale,
        no_wait: a.no_wait,
        test_stop,
    };
    match bvh2gltf_pipeline::build::build(&config, &opts, &log) {
        Ok(summary) => {
            for line in summary.lines() {
                log.always(&line);
            }
            let html = match &a.html {
                Some(p) => write_html(&config, p, &|_| None),
                None => 0,
            };
            i32::from(!summary.ok()).max(html)
        }
        Err(e) => pipeline_error(e),
    }
}

/// Set by Ctrl-C (or SIGTERM) while `watch` runs.
static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

fn run_watch(a: WatchArgs) -> i32 {
    use std::sync::atomic::Ordering;
    let log = a.common.log();
    let config = match a.common.config(&log) {
        Ok(c) => c,
        Err(code) => return code,
    };
    // The first Ctrl-C stops after the conversion under way; a second one exits at once (outputs
    // are written by rename, so even that leaves no partial file).
    if let Err(e) = ctrlc::set_handler(|| {
        if STOP.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
    }) {
        eprintln!("bvh2gltf: warning: cannot handle Ctrl-C: {e}");
    }
    let opts = bvh2gltf_pipeline::watch::WatchOptions {
        jobs: a.common.jobs(),
        settle: std::time::Duration::from_millis(a.settle_ms),
    };
    match bvh2gltf_pipeline::watch::watch(&config, &opts, &log, &STOP) {
        Ok(()) => 0,
        Err(e) => pipeline_error(e),
    }
}

fn run_check(a: CheckArgs) -> i32 {
    let log = a.common.log();
    let config = match a.common.config(&log) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let report = match bvh2gltf_pipeline::check::check(&config, a.common.jobs()) {
        Ok(r) => r,
        Err(e) => return pipeline_error(e),
    };
    let written = write_check(&a, &report);
    let html = match &a.html {
        Some(p) => write_html(&config, p, &|name| {
            report
                .assets
                .iter()
                .find(|x| x.input == name)
                .map(|x| (x.pass, x.reasons.join("; ")))
        }),
        None => 0,
    };
    match written {
        Ok(()) => i32::from(!report.ok()).max(html),
        Err(e) => {
            eprintln!("bvh2gltf: error: {}", shown(&e.to_string()));
            1
        }
    }
}

/// Writes the `--html` index of `build` or `check` and says where; returns 1 when it could not be
/// written, else 0 (inputs that fail to convert are rows of the page, and fail the command anyway).
fn write_html(
    config: &bvh2gltf_pipeline::config::Config,
    path: &std::path::Path,
    verdict: &(dyn Fn(&str) -> bvh2gltf_pipeline::report::Verdict + Sync),
) -> i32 {
    match bvh2gltf_pipeline::report::write_index(config, path, verdict) {
        Ok((pages, failed)) => {
            eprintln!(
                "bvh2gltf: wrote {} ({pages} reports{})",
                shown(&path.display().to_string()),
                if failed > 0 {
                    format!(", {failed} inputs not converted")
                } else {
                    String::new()
                }
            );
            0
        }
        Err(e) => {
            eprintln!("bvh2gltf: error: {}", shown(&e.to_string()));
            1
        }
    }
}

/// Prints a check report and writes its JSON and JUnit files.
fn write_check(a: &CheckArgs, r: &bvh2gltf_pipeline::check::CheckReport) -> anyhow::Result<()> {
    let json_to_stdout = a.json.as_deref() == Some(std::path::Path::new("-"));
    let mut text = String::new();
    for asset in &r.assets {
        for w in &asset.warnings {
            eprintln!("bvh2gltf: warning: {w}");
        }
        if !(a.common.quiet && asset.pass) {
            text.push_str(&shown(&asset.line()));
            text.push('\n');
        }
        if a.common.verbose {
            text.push_str(&format!("     {}\n", shown(&asset.figures())));
        }
    }
    for s in &r.stale {
        eprintln!(
            "bvh2gltf: warning: stale output {}: its input is gone (`bvh2gltf build` removes it)",
            shown(s)
        );
    }
    text.push_str(&r.summary());
    text.push('\n');
    if json_to_stdout {
        eprint!("{text}");
    } else {
        print!("{text}");
    }
    if let Some(p) = &a.json {
        let mut j = serde_json::to_vec_pretty(r)?;
        j.push(b'\n');
        if json_to_stdout {
            std::io::stdout().lock().write_all(&j)?;
        } else {
            create_parent(p)?;
            bvh2gltf_convert::write::write_atomic(p, &j)?;
        }
    }
    if let Some(p) = &a.junit {
        create_parent(p)?;
        bvh2gltf_convert::write::write_atomic(p, bvh2gltf_pipeline::junit::junit(r).as_bytes())?;
    }
    Ok(())
}

/// Creates the folder a report file goes into (as `convert` does for its output).
fn create_parent(p: &std::path::Path) -> anyhow::Result<()> {
    if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
    }
    Ok(())
}

/// Runs the command line; returns the process exit code.
pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() { 2 } else { 0 };
        }
    };
    let result = match cli.command {
        Command::Convert(a) => run_convert(a),
        Command::Info(a) => run_info(a),
        Command::Report(a) => run_report(a),
        Command::Sweep(a) => run_sweep(a),
        Command::Build(a) => return run_build(a),
        Command::Watch(a) => return run_watch(a),
        Command::Check(a) => return run_check(a),
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            // A closed pipe (`bvh2gltf info x.bvh | head`) is not an error of ours.
            if e.downcast_ref::<std::io::Error>()
                .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            {
                return 0;
            }
            // The library's errors carry their causes in their own message: print it once
            // (on one line: a control character in a file name is escaped).
            eprintln!("bvh2gltf: error: {}", shown(&e.to_string()));
            match e.downcast_ref::<bvh2gltf_convert::Error>() {
                Some(bvh2gltf_convert::Error::Usage(_)) => 2,
                _ => 1,
            }
        }
    }
}

fn run_convert(a: ConvertArgs) -> anyhow::Result<()> {
    let output = match (&a.output, a.inputs.as_slice()) {
        (Some(o), _) => o.clone(),
        (None, [one]) => convert::default_output(one),
        (None, _) => {
            return Err(bvh2gltf_convert::Error::Usage(
                "several inputs go into one file: name it with -o (e.g. -o hero.glb)".to_string(),
            )
            .into())
        }
    };
    if let Some(n) = a.jobs {
        // the process's only pool: every parallel stage of the conversion runs on it
        rayon::ThreadPoolBuilder::new()
            .num_threads(usize::from(n))
            .build_global()
            .map_err(|e| anyhow::anyhow!("cannot start {n} worker threads: {e}"))?;
    }
    let settings = Settings::default().patched(&a.settings);
    // one report per clip: one JSON object per line (one line for one input)
    let reports = convert::convert_files(&a.inputs, &output, &settings)?;
    for report in &reports {
        for w in &report.warnings {
            eprintln!("bvh2gltf: warning: {}", shown(w));
        }
        match a.report {
            ReportFormat::Json => {
                let mut out = std::io::stdout().lock();
                serde_json::to_writer(&mut out, report)?;
                writeln!(out)?;
            }
            ReportFormat::Text => eprintln!("{}", shown(&report.summary_line())),
        }
    }
    Ok(())
}

fn run_report(a: ReportArgs) -> anyhow::Result<()> {
    let output = a
        .output
        .clone()
        .unwrap_or_else(|| a.input.with_extension("html"));
    let mut settings = Settings::default().patched(&a.settings);
    // the page is for looking at: the converted file carries the stick figure unless told not to
    settings.preview_mesh = a.settings.preview_mesh.unwrap_or(true);
    let page = bvh2gltf_pipeline::report::report(&a.input, &settings)?;
    for w in &page.report.warnings {
        eprintln!("bvh2gltf: warning: {}", shown(w));
    }
    create_parent(&output)?;
    bvh2gltf_convert::write::write_atomic(&output, page.html.as_bytes())?;
    if let Some(glb) = &a.glb {
        create_parent(glb)?;
        match bvh2gltf_convert::write::Format::from_path(glb) {
            bvh2gltf_convert::write::Format::Glb => {
                bvh2gltf_convert::write::write_atomic(glb, &page.glb)?
            }
            bvh2gltf_convert::write::Format::Gltf => {
                bvh2gltf_convert::write::write_glb_as_gltf(&page.glb, glb).map(|_| ())?
            }
        }
    }
    eprintln!(
        "{} -> {}: {}/{} frames kept, error max {:.3}% of height (worst {} at frame {})",
        shown(&a.input.display().to_string()),
        shown(&output.display().to_string()),
        page.report.kept_frames,
        page.report.frames,
        page.report.error.sampler.max_pct,
        shown(&page.report.error.sampler.max_joint),
        page.report.error.sampler.max_frame
    );
    Ok(())
}

fn run_sweep(a: SweepArgs) -> anyhow::Result<()> {
    // A path that is not there is a mistake in the command: say so before any table is printed.
    if let Some(p) = a.paths.iter().find(|p| !p.exists()) {
        return Err(bvh2gltf_convert::Error::Usage(format!(
            "sweep: {} does not exist (give .bvh files or folders holding them)",
            p.display()
        ))
        .into());
    }
    let files = bvh2gltf_pipeline::sweep::collect_inputs(&a.paths);
    if files.is_empty() {
        anyhow::bail!("no .bvh files in the given paths");
    }
    let mut base = Settings::default()
        .with_scale(a.scale)
        .with_effort(a.effort);
    base.detection.speed_floor = a.speed_floor;
    let thresholds = match &a.thresholds {
        Some(t) => t.clone(),
        None if !a.tolerances.is_empty() => Vec::new(),
        None => vec![10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0],
    };
    // a progress bar on a terminal, nothing otherwise (the tables go to stdout)
    let log = bvh2gltf_pipeline::log::Log::new(
        bvh2gltf_pipeline::log::Verbosity::Normal,
        std::io::IsTerminal::is_terminal(&std::io::stderr()),
    );
    let mut failures = Vec::new();
    if !thresholds.is_empty() {
        let (samples, failed) = bvh2gltf_pipeline::sweep::run(
            &files,
            &base,
            &a.detectors,
            &a.spaces,
            &thresholds,
            &log,
        );
        failures.extend(failed);
        let rows = bvh2gltf_pipeline::sweep::summarize(&samples);
        print!("{}", bvh2gltf_pipeline::sweep::table(&rows));
        if let Some(p) = &a.csv {
            bvh2gltf_convert::write::write_atomic(
                p,
                bvh2gltf_pipeline::sweep::csv(&samples).as_bytes(),
            )?;
        }
        if let Some(p) = &a.svg {
            bvh2gltf_convert::write::write_atomic(
                p,
                bvh2gltf_pipeline::sweep::svg(&rows).as_bytes(),
            )?;
        }
    }
    if !a.tolerances.is_empty() {
        let (samples, failed) =
            bvh2gltf_pipeline::sweep::run_bounded(&files, &base, &a.tolerances, &a.compress, &log);
        failures.extend(failed);
        if !thresholds.is_empty() {
            println!();
        }
        print!("{}", bvh2gltf_pipeline::sweep::bounded_table(&samples));
        if let Some(p) = &a.bounded_csv {
            bvh2gltf_convert::write::write_atomic(
                p,
                bvh2gltf_pipeline::sweep::bounded_csv(&samples).as_bytes(),
            )?;
        }
    }
    for f in &failures {
        eprintln!("bvh2gltf: error: {}", shown(&f.to_string()));
    }
    if !failures.is_empty() {
        anyhow::bail!("{} file(s) failed", failures.len());
    }
    Ok(())
}

fn run_info(a: InfoArgs) -> anyhow::Result<()> {
    let bvh = convert::read_bvh(&a.input, a.strict)?;
    for w in &bvh.warnings {
        eprintln!(
            "bvh2gltf: warning: {}:{}: {}",
            shown(&a.input.display().to_string()),
            w.line,
            shown(&w.message)
        );
    }
    if let Some(w) = bvh2gltf_convert::clip::slow_frame_time(&bvh) {
        eprintln!(
            "bvh2gltf: warning: {}: {}",
            shown(&a.input.display().to_string()),
            shown(&w)
        );
    }
    let height = skeleton::height(&bvh);
    let scale = auto_scale(
        skeleton::body_size(&bvh),
        bvh2gltf_convert::clip::full_body(&bvh),
    );
    let positions = bvh2gltf_convert::clip::choose_positions(&bvh, a.up, height);
    let mut out = std::io::stdout().lock();
    if a.json {
        let joints: Vec<serde_json::Value> = bvh
            .joints
            .iter()
            .map(|j| {
                serde_json::json!({
                    "name": j.name,
                    "parent": j.parent.map(|p| bvh.joints[p].name.clone()),
                    "end_site": j.end_site,
                    "offset": j.offset,
                    "channels": j.channels.iter().map(|c| c.name()).collect::<Vec<_>>(),
                })
            })
            .collect();
        let v = serde_json::json!({
            "input": a.input.display().to_string(),
            "joints": bvh.joint_count(),
            "end_sites": bvh.joints.len() - bvh.joint_count(),
            "channels": bvh.channels,
            "frames": bvh.frames,
            "frame_time": bvh.frame_time,
            "fps": 1.0 / bvh.frame_time,
            "duration": bvh.duration(),
            "height": height,
            "scale_auto": scale.factor,
            "scale_reason": scale.reason,
            "positions": positions.mode,
            "positions_reason": positions.reason,
            "effectors": bvh2gltf_convert::effectors::detect(&bvh).iter().map(|e| serde_json::json!({
                "part": e.part.name(),
                "joint": bvh.joints[e.joint].name,
                "chain": e.chain.iter().map(|&j| bvh.joints[j].name.clone()).collect::<Vec<_>>(),
                "solver": e.solver,
            })).collect::<Vec<_>>(),
            "skeleton": joints,
            "warnings": bvh.warnings.iter().map(|w| format!("line {}: {}", w.line, w.message)).collect::<Vec<_>>(),
        });
        serde_json::to_writer(&mut out, &v)?;
        writeln!(out)?;
    } else {
        write!(
            out,
            "{}",
            info_text(
                &a.input.display().to_string(),
                &bvh,
                height,
                &scale.reason,
                &positions
            )
        )?;
    }
    Ok(())
}

/// The text form of `info`.
pub fn info_text(
    name: &str,
    bvh: &Bvh,
    height: f64,
    scale_reason: &str,
    positions: &bvh2gltf_convert::clip::PositionsChoice,
) -> String {
    let mut s = String::new();
    s.push_str(&format!("{name}\n"));
    s.push_str(&format!(
        "  {} frames at {:.4} fps ({:.3} s), frame time {} s\n",
        bvh.frames,
        1.0 / bvh.frame_time,
        bvh.duration(),
        bvh.frame_time
    ));
    s.push_str(&format!(
        "  {} joints + {} End Sites, {} channels per frame\n",
        bvh.joint_count(),
        bvh.joints.len() - bvh.joint_count(),
        bvh.channels
    ));
    s.push_str(&format!("  height {height:.4} units; {scale_reason}\n"));
    s.push_str(&format!(
        "  position channels: {} ({})\n",
        positions.mode.name(),
        positions.reason
    ));
    let effectors = bvh2gltf_convert::effectors::detect(bvh);
    if effectors.is_empty() {
        s.push_str("effectors: none detected (name them with --effectors)\n");
    } else {
        s.push_str("effectors:\n");
        for e in &effectors {
            let chain: Vec<&str> = e
                .chain
                .iter()
                .map(|&j| bvh.joints[j].name.as_str())
                .collect();
            s.push_str(&format!(
                "  {:<10} {}  (IK chain {}, {})\n",
                e.part.name(),
                bvh.joints[e.joint].name,
                chain.join(" > "),
                match e.solver {
                    bvh2gltf_convert::effectors::Solver::TwoBone => "two-bone",
                    bvh2gltf_convert::effectors::Solver::Ccd => "CCD",
                }
            ));
        }
    }
    s.push_str("skeleton:\n");
    let mut depth = vec![0usize; bvh.joints.len()];
    for (i, j) in bvh.joints.iter().enumerate() {
        depth[i] = j.parent.map_or(0, |p| depth[p] + 1);
        let chans: Vec<&str> = j.channels.iter().map(|c| c.name()).collect();
        s.push_str(&format!(
            "  {}{}{}  offset ({}, {}, {})\n",
            "  ".repeat(depth[i]),
            j.name,
            if j.end_site {
                " (End Site)".to_string()
            } else {
                format!(" [{}]", chans.join(" "))
            },
            j.offset[0],
            j.offset[1],
            j.offset[2]
        ));
    }
    s
}
