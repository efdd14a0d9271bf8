//! size-table: regenerates `docs/SIZE.md` and `docs/size.csv`, the size/error comparison of
//! bvh2gltf's outputs with the public glTF optimizers (glTF-Transform `resample`, gltfpack).
//!
//! Every output, ours and the peers', is measured by the same independent checker
//! (`../shared/tools/oracle`, three.js loaders) with the scale from our `--keys all` report, and
//! validated with the Khronos glTF-Validator (`../shared/tools/validate`). The peers are always
//! fed our `--keys all` output.
//!
//! ```text
//! cargo run --release --example size-table -- [--bin target/release/bvh2gltf] [--corpus ../shared/corpus]
//!     [--tools ../shared/tools] [--out docs] [--cache target/size-table-cache | --no-cache]
//!     [--jobs 2] [--only SUBSTRING]... [--timeout SECONDS]
//! ```
//!
//! Variants of ours that the binary rejects (non-zero exit on every file, e.g. a `--keys bounded`
//! or `--compress meshopt` it does not know yet) are shown as `n/a`; a variant that works on some
//! files and fails on others is shown as `error` on the failing ones. Any failing tool run is an
//! `error` cell with a short reason on stderr; it never stops the run.
//!
//! Peer results depend only on our `--keys all` bytes (plus the BVH, the scale and the tool
//! versions), so they are cached under `--cache` keyed by a hash of those and the variant; the
//! measurements of our own outputs are cached by a hash of the output bytes. A rerun with a new
//! binary therefore only re-measures what changed.

use anyhow::{anyhow, bail, Context, Result};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Error bounds (in % of the skeleton height) of the `--keys bounded` variants and the summary.
const BOUNDS: [&str; 3] = ["0.03", "0.1", "0.5"];
/// Least best-peer file sizes (bytes) of the summary's geomeans over the larger files.
const SIZE_CLASSES: [u64; 4] = [0, 20_000, 50_000, 100_000];
/// Bumped when the layout of a cache entry or the way it is measured changes.
const CACHE_VERSION: &str = "size-table-cache-v2";
const MESHOPT_EXTS: [&str; 2] = ["EXT_meshopt_compression", "KHR_meshopt_compression"];
/// Only widens the component types allowed for *mesh* attributes: in a file without meshes
/// (gltfpack declares it on every output) the data is core glTF.
const MESH_QUANTIZATION: &str = "KHR_mesh_quantization";

const HELP: &str = "\
size-table: regenerate docs/SIZE.md and docs/size.csv (bvh2gltf vs glTF-Transform and gltfpack,
all measured by ../shared/tools/oracle and ../shared/tools/validate)

Usage: cargo run --release --example size-table -- [OPTIONS]

Options:
  --bin PATH        bvh2gltf binary (default: target/release/bvh2gltf)
  --corpus DIR      folder searched recursively for *.bvh (default: ../shared/corpus)
  --tools DIR       folder with oracle, validate, gltf-transform, gltfpack (default: ../shared/tools)
  --out DIR         where SIZE.md and size.csv are written (default: docs)
  --cache DIR       measurement cache, reused on reruns (default: target/size-table-cache)
  --no-cache        measure everything again and do not write the cache
  --jobs N          parallel tool runs (default: 2)
  --only SUBSTRING  only corpus files whose path contains SUBSTRING (repeatable; any may match)
  --timeout SECS    kill a single tool run after SECS seconds (default: 600)
  -h, --help        print this help
";

// ---------------------------------------------------------------------------------------------
// Options

struct Opts {
    bin: PathBuf,
    corpus: PathBuf,
    tools: PathBuf,
    out: PathBuf,
    cache: Option<PathBuf>,
    jobs: usize,
    only: Vec<String>,
    timeout: Duration,
}

fn parse_opts(args: &[String]) -> Result<Opts> {
    let mut o = Opts {
        bin: PathBuf::from("target/release/bvh2gltf"),
        corpus: PathBuf::from("../shared/corpus"),
        tools: PathBuf::from("../shared/tools"),
        out: PathBuf::from("docs"),
        cache: Some(PathBuf::from("target/size-table-cache")),
        jobs: 2,
        only: Vec::new(),
        timeout: Duration::from_secs(600),
    };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let (name, inline) = match a.split_once('=') {
            Some((n, v)) if n.starts_with("--") => (n, Some(v.to_string())),
            _ => (a.as_str(), None),
        };
        let mut value = |n: &str| -> Result<String> {
            match &inline {
                Some(v) => Ok(v.clone()),
                None => it
                    .next()
                    .cloned()
                    .ok_or_else(|| anyhow!("{n} needs a value")),
            }
        };
        match name {
            "-h" | "--help" => {
                print!("{HELP}");
                std::process::exit(0);
            }
            "--bin" => o.bin = value(name)?.into(),
            "--corpus" => o.corpus = value(name)?.into(),
            "--tools" => o.tools = value(name)?.into(),
            "--out" => o.out = value(name)?.into(),
            "--cache" => o.cache = Some(value(name)?.into()),
            "--no-cache" => o.cache = None,
            "--jobs" => {
                o.jobs = value(name)?.parse().context("--jobs")?;
                if o.jobs == 0 {
                    bail!("--jobs must be at least 1");
                }
            }
            "--only" => o.only.push(value(name)?),
            "--timeout" => {
                o.timeout = Duration::from_secs_f64(value(name)?.parse().context("--timeout")?)
            }
            _ => bail!("unknown argument '{a}' (see --help)"),
        }
    }
    Ok(o)
}

// ---------------------------------------------------------------------------------------------
// Variants

#[derive(Clone, Copy, PartialEq, Eq)]
enum Tool {
    Ours,
    GltfTransform,
    Gltfpack,
}

struct Variant {
    /// Short column id.
    id: String,
    /// Who made the file.
    who: &'static str,
    tool: Tool,
    /// Command-line template; `{bvh}`, `{in}` (our `--keys all` .glb) and `{out}` are replaced.
    args: Vec<String>,
    /// Ours, and possibly not supported by the binary yet: a rejection is `n/a`, not `error`.
    optional: bool,
}

impl Variant {
    fn is_peer(&self) -> bool {
        self.tool != Tool::Ours
    }
    fn command(&self) -> String {
        let prog = match self.tool {
            Tool::Ours => "bvh2gltf",
            Tool::GltfTransform => "gltf-transform",
            Tool::Gltfpack => "gltfpack",
        };
        let mut s = prog.to_string();
        for a in &self.args {
            s.push(' ');
            s.push_str(
                &a.replace("{in}", "all.glb")
                    .replace("{out}", "out.glb")
                    .replace("{bvh}", "in.bvh"),
            );
        }
        s
    }
}

fn strs(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

fn variants() -> Vec<Variant> {
    let ours = |id: String, extra: &[&str], optional: bool| {
        let mut args = strs(&["convert", "{bvh}", "-o", "{out}"]);
        args.extend(strs(extra));
        args.extend(strs(&["--report", "json"]));
        Variant {
            id,
            who: "ours",
            tool: Tool::Ours,
            args,
            optional,
        }
    };
    let mut v = vec![
        ours("all".into(), &["--keys", "all"], false),
        ours("feat".into(), &[], false),
    ];
    for b in BOUNDS {
        let tol = format!("{b}%");
        v.push(ours(
            format!("b{b}"),
            &["--keys", "bounded", "--tolerance", &tol],
            true,
        ));
        v.push(ours(
            format!("b{b}+mo"),
            &[
                "--keys",
                "bounded",
                "--tolerance",
                &tol,
                "--compress",
                "meshopt",
            ],
            true,
        ));
    }
    let peer = |id: &str, who, tool, args: &[&str]| Variant {
        id: id.into(),
        who,
        tool,
        args: strs(args),
        optional: false,
    };
    v.push(peer(
        "gt",
        "glTF-Transform",
        Tool::GltfTransform,
        &["resample", "{in}", "{out}"],
    ));
    v.push(peer(
        "gt-1e-3",
        "glTF-Transform",
        Tool::GltfTransform,
        &["resample", "{in}", "{out}", "--tolerance", "0.001"],
    ));
    v.push(peer(
        "gp",
        "gltfpack",
        Tool::Gltfpack,
        &["-i", "{in}", "-o", "{out}"],
    ));
    v.push(peer(
        "gp-af0",
        "gltfpack",
        Tool::Gltfpack,
        &["-i", "{in}", "-o", "{out}", "-af", "0"],
    ));
    v.push(peer(
        "gp-af0-cc",
        "gltfpack",
        Tool::Gltfpack,
        &["-i", "{in}", "-o", "{out}", "-af", "0", "-cc"],
    ));
    v
}

// ---------------------------------------------------------------------------------------------
// Measurements

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Status {
    Ok,
    NotAvailable,
    Error,
}

#[derive(Clone)]
struct Meas {
    status: Status,
    reason: String,
    bytes: Option<u64>,
    ext_required: Vec<String>,
    ext_used: Vec<String>,
    /// Number of meshes in the file (decides whether `KHR_mesh_quantization` matters).
    meshes: u64,
    /// Number of animations in the file (a converter output without one lost the clip).
    animations: u64,
    /// The oracle's final `key=value` line.
    oracle: BTreeMap<String, String>,
    /// Validator errors, warnings, infos, hints.
    val: Option<[u64; 4]>,
    cached: bool,
}

impl Meas {
    fn fail(status: Status, reason: impl Into<String>) -> Meas {
        Meas {
            status,
            reason: reason.into(),
            bytes: None,
            ext_required: Vec::new(),
            ext_used: Vec::new(),
            meshes: 0,
            animations: 0,
            oracle: BTreeMap::new(),
            val: None,
            cached: false,
        }
    }
    fn ok(&self) -> bool {
        self.status == Status::Ok
    }
    fn num(&self, k: &str) -> Option<f64> {
        self.oracle.get(k).and_then(|v| v.parse().ok())
    }
    fn max_err(&self) -> Option<f64> {
        self.num("max_err_pct").filter(|_| self.ok())
    }
    fn mean_err(&self) -> Option<f64> {
        self.num("mean_err_pct").filter(|_| self.ok())
    }
    fn size(&self) -> Option<u64> {
        self.bytes.filter(|_| self.ok())
    }
    /// Playable as core glTF: nothing required, or only `KHR_mesh_quantization` in a file
    /// without meshes (where it changes nothing).
    fn core(&self) -> bool {
        self.ext_required
            .iter()
            .all(|e| e == MESH_QUANTIZATION && self.meshes == 0)
    }
    fn meshopt(&self) -> bool {
        self.ext_required
            .iter()
            .any(|e| MESHOPT_EXTS.contains(&e.as_str()))
    }
    fn to_json(&self) -> Value {
        json!({
            "bytes": self.bytes, "ext_required": self.ext_required, "ext_used": self.ext_used,
            "meshes": self.meshes, "animations": self.animations, "oracle": self.oracle, "val": self.val, "reason": self.reason,
        })
    }
    fn from_json(v: &Value) -> Option<Meas> {
        let list = |k: &str| -> Option<Vec<String>> {
            v.get(k)?
                .as_array()?
                .iter()
                .map(|x| x.as_str().map(str::to_string))
                .collect()
        };
        let oracle = v
            .get("oracle")?
            .as_object()?
            .iter()
            .map(|(k, x)| Some((k.clone(), x.as_str()?.to_string())))
            .collect::<Option<_>>()?;
        let val = v
            .get("val")?
            .as_array()?
            .iter()
            .map(Value::as_u64)
            .collect::<Option<Vec<u64>>>()?;
        Some(Meas {
            status: Status::Ok,
            reason: v.get("reason")?.as_str()?.to_string(),
            bytes: Some(v.get("bytes")?.as_u64()?),
            ext_required: list("ext_required")?,
            ext_used: list("ext_used")?,
            meshes: v.get("meshes")?.as_u64()?,
            animations: v.get("animations")?.as_u64()?,
            oracle,
            val: Some(val.try_into().ok()?),
            cached: true,
        })
    }
}

// ---------------------------------------------------------------------------------------------
// Small helpers: processes, hashing, GLB, time

struct Run {
    code: Option<i32>,
    stdout: String,
    stderr: String,
    timed_out: bool,
}

impl Run {
    fn success(&self) -> bool {
        self.code == Some(0) && !self.timed_out
    }
    /// A one-line reason for a failed run: exit status and the last line of its output.
    fn reason(&self) -> String {
        // Prefer the tool's own "error: ..." line (clap ends with a "try --help" hint).
        let error = |s: &str| {
            s.lines()
                .map(str::trim)
                .find(|l| l.to_ascii_lowercase().starts_with("error"))
                .map(str::to_string)
        };
        let last = |s: &str| {
            s.lines()
                .rev()
                .map(str::trim)
                .find(|l| !l.is_empty())
                .map(str::to_string)
        };
        let line = error(&self.stderr)
            .or_else(|| last(&self.stderr))
            .or_else(|| last(&self.stdout))
            .unwrap_or_default();
        let status = if self.timed_out {
            "timed out".to_string()
        } else {
            match self.code {
                Some(c) => format!("exit {c}"),
                None => "killed by a signal".to_string(),
            }
        };
        short(&format!("{status}: {line}"))
    }
}

fn short(s: &str) -> String {
    let s = s.replace(['\n', '\r'], " ");
    if s.chars().count() > 200 {
        s.chars().take(197).collect::<String>() + "..."
    } else {
        s
    }
}

fn run(prog: &Path, args: &[String], timeout: Duration) -> Result<Run> {
    let mut child = Command::new(prog)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot start {}", prog.display()))?;
    let reader = |mut r: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut buf = Vec::new();
            let _ = r.read_to_end(&mut buf);
            String::from_utf8_lossy(&buf).into_owned()
        })
    };
    let out = reader(Box::new(child.stdout.take().expect("piped stdout")));
    let err = reader(Box::new(child.stderr.take().expect("piped stderr")));
    let start = Instant::now();
    let mut timed_out = false;
    let status = loop {
        if let Some(st) = child.try_wait()? {
            break st;
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            timed_out = true;
            break child.wait()?;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Ok(Run {
        code: status.code(),
        stdout: out.join().unwrap_or_default(),
        stderr: err.join().unwrap_or_default(),
        timed_out,
    })
}

/// FNV-1a, 128 bit: a stable (toolchain-independent) content hash for the cache keys.
struct Fnv(u128);

impl Fnv {
    fn new() -> Fnv {
        Fnv(0x6c62_272e_07bb_0142_62b2_8217_5629_5c58)
    }
    fn raw(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= u128::from(x);
            self.0 = self
                .0
                .wrapping_mul(0x0000_0000_0100_0000_0000_0000_0000_013b);
        }
    }
    /// Length-prefixed, so consecutive fields cannot run into each other.
    fn field(&mut self, b: impl AsRef<[u8]>) -> &mut Fnv {
        let b = b.as_ref();
        self.raw(&(b.len() as u64).to_le_bytes());
        self.raw(b);
        self
    }
    fn hex(&self) -> String {
        format!("{:032x}", self.0)
    }
}

fn hash_of(b: &[u8]) -> String {
    Fnv::new().field(b).hex()
}

/// The JSON chunk of a .glb (or the whole file for .gltf).
fn gltf_json(bytes: &[u8]) -> Result<Value> {
    if bytes.len() >= 4 && &bytes[0..4] == b"glTF" {
        if bytes.len() < 20 || &bytes[16..20] != b"JSON" {
            bail!("GLB without a JSON chunk");
        }
        let len = u32::from_le_bytes(bytes[12..16].try_into()?) as usize;
        let chunk = bytes
            .get(20..20 + len)
            .ok_or_else(|| anyhow!("truncated GLB JSON chunk"))?;
        Ok(serde_json::from_slice(chunk)?)
    } else {
        Ok(serde_json::from_slice(bytes)?)
    }
}

fn json_strings(v: &Value, key: &str) -> Vec<String> {
    let mut out: Vec<String> = v
        .get(key)
        .and_then(Value::as_array)
        .map(|a| {
            a.iter()
                .filter_map(|x| x.as_str().map(str::to_string))
                .collect()
        })
        .unwrap_or_default();
    out.sort();
    out
}

fn utc_now() -> String {
    utc(SystemTime::now())
}

fn utc(t: SystemTime) -> String {
    let secs = t
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    let (days, sod) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02} UTC",
        sod / 3600,
        sod % 3600 / 60
    )
}

fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:%+,@".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

fn find_bvh(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    for e in fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))? {
        let p = e?.path();
        if p.is_dir() {
            find_bvh(&p, out)?;
        } else if p.extension().is_some_and(|x| x.eq_ignore_ascii_case("bvh")) {
            out.push(p);
        }
    }
    Ok(())
}

/// Runs `f` over `items` on `jobs` threads; results in input order.
fn pool<T: Sync, R: Send>(jobs: usize, items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<R>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..jobs.clamp(1, items.len().max(1)) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(item) = items.get(i) else { break };
                let r = f(item);
                results.lock().unwrap_or_else(|e| e.into_inner())[i] = Some(r);
            });
        }
    });
    results
        .into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .into_iter()
        .map(|r| r.expect("every job ran"))
        .collect()
}

struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.0);
    }
}

// ---------------------------------------------------------------------------------------------
// The run

struct Ctx {
    bin: PathBuf,
    tools: PathBuf,
    cache: Option<PathBuf>,
    timeout: Duration,
    /// Versions and script hashes of the checker and the peers: part of every cache key.
    toolsig: String,
}

struct FileCtx {
    rel: String,
    bvh: PathBuf,
    bvh_hash: String,
    size: u64,
    dir: PathBuf,
    /// Our `--keys all` output, its hash and its report's scale.
    all: Result<(PathBuf, String, f64), String>,
}

impl Ctx {
    fn cache_get(&self, key: &str) -> Option<Meas> {
        let p = self.cache.as_ref()?.join(format!("{key}.json"));
        let v: Value = serde_json::from_slice(&fs::read(p).ok()?).ok()?;
        Meas::from_json(&v)
    }

    fn cache_put(&self, key: &str, m: &Meas) {
        let Some(dir) = &self.cache else { return };
        if !m.ok() || m.val.is_none() {
            return;
        }
        // Unique per write: two jobs whose outputs are byte-identical share the key.
        static WRITES: AtomicUsize = AtomicUsize::new(0);
        let n = WRITES.fetch_add(1, Ordering::SeqCst);
        let tmp = dir.join(format!(".{key}.{}.{n}.tmp", std::process::id()));
        let res = fs::write(&tmp, serde_json::to_vec(&m.to_json()).unwrap_or_default())
            .and_then(|_| fs::rename(&tmp, dir.join(format!("{key}.json"))));
        if let Err(e) = res {
            eprintln!("warning: cannot write cache entry {key}: {e}");
        }
    }

    /// Oracle + validator on one output.
    fn measure(&self, f: &FileCtx, glb: &Path, scale: f64) -> Meas {
        let bytes = match fs::read(glb) {
            Ok(b) => b,
            Err(e) => return Meas::fail(Status::Error, format!("no output: {e}")),
        };
        let key = Fnv::new()
            .field("measure")
            .field(&self.toolsig)
            .field(&bytes)
            .field(&f.bvh_hash)
            .field(scale.to_string())
            .hex();
        let animations = gltf_json(&bytes).map_or(0, |j| {
            j.get("animations")
                .and_then(Value::as_array)
                .map_or(0, |a| a.len() as u64)
        });
        if let Some(m) = self.cache_get(&key) {
            return m;
        }
        let mut m = Meas::fail(Status::Ok, "");
        m.bytes = Some(bytes.len() as u64);
        m.animations = animations;
        match gltf_json(&bytes) {
            Ok(j) => {
                m.ext_required = json_strings(&j, "extensionsRequired");
                m.ext_used = json_strings(&j, "extensionsUsed");
                m.meshes = j
                    .get("meshes")
                    .and_then(Value::as_array)
                    .map_or(0, |a| a.len() as u64);
            }
            Err(e) => {
                return Meas {
                    status: Status::Error,
                    reason: short(&format!("unreadable glTF: {e}")),
                    ..m
                }
            }
        }
        let glb_s = glb.display().to_string();
        let args = vec![
            "--bvh".into(),
            f.bvh.display().to_string(),
            "--gltf".into(),
            glb_s.clone(),
            "--scale".into(),
            scale.to_string(),
        ];
        match run(&self.tools.join("oracle"), &args, self.timeout) {
            Ok(r) => {
                let line = r.stdout.lines().rev().find(|l| l.contains("max_err_pct="));
                match line {
                    Some(line) if r.success() => {
                        m.oracle = line
                            .split_whitespace()
                            .filter_map(|kv| kv.split_once('='))
                            .map(|(k, v)| (k.to_string(), v.to_string()))
                            .collect();
                        if m.num("max_err_pct").is_none() || m.num("mean_err_pct").is_none() {
                            return Meas {
                                status: Status::Error,
                                reason: short(&format!("oracle: no error figures in '{line}'")),
                                ..m
                            };
                        }
                    }
                    _ => {
                        return Meas {
                            status: Status::Error,
                            reason: format!("oracle {}", r.reason()),
                            ..m
                        }
                    }
                }
            }
            Err(e) => {
                return Meas {
                    status: Status::Error,
                    reason: short(&format!("oracle: {e:#}")),
                    ..m
                }
            }
        }
        match run(&self.tools.join("validate"), &[glb_s], self.timeout) {
            Ok(r) => {
                let line = r.stdout.lines().rev().find(|l| l.starts_with("errors="));
                let nums = line.map(|l| {
                    let kv: BTreeMap<&str, u64> = l
                        .split_whitespace()
                        .filter_map(|kv| kv.split_once('='))
                        .filter_map(|(k, v)| Some((k, v.parse().ok()?)))
                        .collect();
                    ["errors", "warnings", "infos", "hints"].map(|k| kv.get(k).copied())
                });
                match nums {
                    Some([Some(e), Some(w), Some(i), Some(h)]) => m.val = Some([e, w, i, h]),
                    _ => m.reason = format!("validator {}", r.reason()),
                }
            }
            Err(e) => m.reason = short(&format!("validator: {e:#}")),
        }
        self.cache_put(&key, &m);
        m
    }

    /// Our `--keys all` conversion (phase 1: the peers' input and the scale).
    fn convert_all(&self, f: &mut FileCtx, v: &Variant) {
        let out = f.dir.join("all.glb");
        let res = (|| -> Result<(PathBuf, String, f64), String> {
            fs::create_dir_all(&f.dir)
                .map_err(|e| format!("cannot create {}: {e}", f.dir.display()))?;
            let r = run(&self.bin, &fill(&v.args, f, &out), self.timeout)
                .map_err(|e| short(&format!("{e:#}")))?;
            if !r.success() {
                return Err(format!("bvh2gltf --keys all {}", r.reason()));
            }
            let report: Value = r
                .stdout
                .lines()
                .rev()
                .find(|l| l.trim_start().starts_with('{'))
                .and_then(|l| serde_json::from_str(l).ok())
                .ok_or("bvh2gltf --keys all: no JSON report on stdout")?;
            let scale = report
                .get("scale")
                .and_then(Value::as_f64)
                .ok_or("bvh2gltf --keys all: report has no 'scale'")?;
            let bytes =
                fs::read(&out).map_err(|e| format!("bvh2gltf --keys all: no output: {e}"))?;
            Ok((out.clone(), hash_of(&bytes), scale))
        })();
        f.all = res;
    }

    fn job(&self, f: &FileCtx, v: &Variant) -> Meas {
        let (all, all_hash, scale) = match &f.all {
            Ok((p, h, s)) => (p, h, *s),
            Err(e) => return Meas::fail(Status::Error, format!("no --keys all output ({e})")),
        };
        if v.id == "all" {
            return self.measure(f, all, scale);
        }
        let out = f.dir.join(format!("{}.glb", v.id));
        let m = if v.tool == Tool::Ours {
            match run(&self.bin, &fill(&v.args, f, &out), self.timeout) {
                Ok(r) if r.success() => self.measure(f, &out, scale),
                Ok(r) => Meas::fail(
                    if v.optional {
                        Status::NotAvailable
                    } else {
                        Status::Error
                    },
                    format!("bvh2gltf {}", r.reason()),
                ),
                Err(e) => Meas::fail(Status::Error, short(&format!("{e:#}"))),
            }
        } else {
            let key = Fnv::new()
                .field("peer")
                .field(&self.toolsig)
                .field(v.args.join("\u{1f}"))
                .field(all_hash)
                .field(&f.bvh_hash)
                .field(scale.to_string())
                .hex();
            if let Some(m) = self.cache_get(&key) {
                return m;
            }
            let prog = self.tools.join(match v.tool {
                Tool::GltfTransform => "gltf-transform",
                _ => "gltfpack",
            });
            let m = match run(&prog, &fill(&v.args, f, &out), self.timeout) {
                Ok(r) if r.success() && out.is_file() => self.measure(f, &out, scale),
                Ok(r) if r.success() => Meas::fail(
                    Status::Error,
                    format!("{}: exit 0 but no output file", v.who),
                ),
                Ok(r) => Meas::fail(Status::Error, format!("{} {}", v.who, r.reason())),
                Err(e) => Meas::fail(Status::Error, short(&format!("{e:#}"))),
            };
            self.cache_put(&key, &m);
            m
        };
        let _ = fs::remove_file(&out);
        m
    }
}

fn fill(args: &[String], f: &FileCtx, out: &Path) -> Vec<String> {
    let all = match &f.all {
        Ok((p, _, _)) => p.display().to_string(),
        Err(_) => String::new(),
    };
    args.iter()
        .map(|a| {
            a.replace("{bvh}", &f.bvh.display().to_string())
                .replace("{in}", &all)
                .replace("{out}", &out.display().to_string())
        })
        .collect()
}

fn first_line(prog: &Path, args: &[&str]) -> Option<String> {
    let r = run(prog, &strs(args), Duration::from_secs(120)).ok()?;
    if !r.success() {
        return None;
    }
    let text = if r.stdout.trim().is_empty() {
        r.stderr
    } else {
        r.stdout
    };
    text.lines()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .map(str::to_string)
}

/// Tool versions for the header, and a signature of the checker and the peers for the cache.
fn tool_versions(o: &Opts) -> (Vec<(String, String)>, String) {
    let mut v = Vec::new();
    let unknown = || "unknown".to_string();
    let ours =
        first_line(&o.bin, &["--version"]).map(|s| s.trim_start_matches("bvh2gltf ").to_string());
    v.push(("bvh2gltf".into(), ours.unwrap_or_else(unknown)));
    let lock: Option<Value> = fs::read(o.tools.join("package-lock.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok());
    let pkg = |name: &str| -> Option<String> {
        Some(
            lock.as_ref()?
                .get("packages")?
                .get(format!("node_modules/{name}"))?
                .get("version")?
                .as_str()?
                .to_string(),
        )
    };
    let gt = first_line(&o.tools.join("gltf-transform"), &["--version"])
        .or_else(|| pkg("@gltf-transform/cli"));
    v.push(("glTF-Transform".into(), gt.unwrap_or_else(unknown)));
    let gp = first_line(&o.tools.join("gltfpack"), &["-v"])
        .map(|s| s.trim_start_matches("gltfpack ").to_string());
    let gp = match (gp, pkg("gltfpack")) {
        (Some(a), Some(b)) if a != b => format!("{a} (npm {b})"),
        (a, b) => a.or(b).unwrap_or_else(unknown),
    };
    v.push(("gltfpack".into(), gp));
    v.push((
        "three.js (oracle)".into(),
        pkg("three").unwrap_or_else(unknown),
    ));
    v.push((
        "glTF-Validator".into(),
        pkg("gltf-validator").unwrap_or_else(unknown),
    ));
    v.push((
        "node".into(),
        first_line(Path::new("node"), &["--version"]).unwrap_or_else(unknown),
    ));
    let mut sig = Fnv::new();
    sig.field(CACHE_VERSION);
    for (k, x) in &v {
        if k != "bvh2gltf" {
            sig.field(k).field(x);
        }
    }
    for f in [
        "oracle.mjs",
        "validate.mjs",
        "package-lock.json",
        "oracle",
        "validate",
        "gltfpack",
        "gltf-transform",
    ] {
        sig.field(f)
            .field(fs::read(o.tools.join(f)).unwrap_or_default());
    }
    (v, sig.hex())
}

/// "commit X (clean|with local changes: ...), binary PATH (N bytes, built T, hash H)".
fn provenance(o: &Opts) -> String {
    let git = |args: &[&str]| -> Option<String> {
        let r = run(Path::new("git"), &strs(args), Duration::from_secs(60)).ok()?;
        r.success().then(|| r.stdout.trim_end().to_string())
    };
    let generated = [o.out.join("SIZE.md"), o.out.join("size.csv")]
        .map(|p| p.display().to_string().trim_start_matches("./").to_string());
    let commit = match git(&["rev-parse", "HEAD"]) {
        Some(head) => {
            let changed: Vec<String> = git(&["status", "--porcelain", "--untracked-files=no"])
                .unwrap_or_default()
                .lines()
                .filter_map(|l| l.get(3..))
                .filter(|p| !generated.iter().any(|g| g == p))
                .map(|p| format!("`{p}`"))
                .collect();
            let state = if changed.is_empty() {
                "clean tree".to_string()
            } else {
                format!("local changes in {}", changed.join(", "))
            };
            format!("commit `{head}` ({state})")
        }
        None => "no git commit found".to_string(),
    };
    let bin = match fs::read(&o.bin) {
        Ok(b) => {
            let built = fs::metadata(&o.bin)
                .and_then(|m| m.modified())
                .map(utc)
                .unwrap_or_else(|_| "?".into());
            format!(
                "binary `{}` ({} bytes, built {built}, FNV-1a-128 `{}`)",
                o.bin.display(),
                b.len(),
                hash_of(&b)
            )
        }
        Err(e) => format!("binary `{}` unreadable: {e}", o.bin.display()),
    };
    format!("{commit}, {bin}")
}

fn main() {
    if let Err(e) = real_main() {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn real_main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let opts = parse_opts(&args[1..])?;
    let started = Instant::now();
    let date = utc_now();

    let mut paths = Vec::new();
    find_bvh(&opts.corpus, &mut paths)?;
    paths.sort();
    let rel_of = |p: &Path| {
        p.strip_prefix(&opts.corpus)
            .unwrap_or(p)
            .to_string_lossy()
            .replace('\\', "/")
    };
    paths.retain(|p| {
        opts.only.is_empty() || opts.only.iter().any(|s| rel_of(p).contains(s.as_str()))
    });
    if paths.is_empty() {
        bail!("no .bvh files under {} match", opts.corpus.display());
    }
    if !opts.bin.is_file() {
        bail!(
            "bvh2gltf binary {} not found (build it, or pass --bin)",
            opts.bin.display()
        );
    }
    if let Some(c) = &opts.cache {
        fs::create_dir_all(c).with_context(|| format!("cannot create cache {}", c.display()))?;
    }
    fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create {}", opts.out.display()))?;
    let tmp = TempDir(std::env::temp_dir().join(format!("size-table-{}", std::process::id())));
    fs::create_dir_all(&tmp.0)?;

    let (versions, toolsig) = tool_versions(&opts);
    let provenance = provenance(&opts);
    eprintln!("size-table: {provenance}");
    let ctx = Ctx {
        bin: opts.bin.clone(),
        tools: opts.tools.clone(),
        cache: opts.cache.clone(),
        timeout: opts.timeout,
        toolsig,
    };
    let vars = variants();
    eprintln!(
        "size-table: {} files x {} variants, {} jobs",
        paths.len(),
        vars.len(),
        opts.jobs
    );

    // Phase 1: our --keys all output per file (the peers' input and the oracle's scale).
    let mut files: Vec<FileCtx> = Vec::new();
    for (i, p) in paths.iter().enumerate() {
        let data = fs::read(p).with_context(|| format!("cannot read {}", p.display()))?;
        files.push(FileCtx {
            rel: rel_of(p),
            bvh: p.clone(),
            bvh_hash: hash_of(&data),
            size: data.len() as u64,
            dir: tmp.0.join(i.to_string()),
            all: Err("not run".into()),
        });
    }
    let all_variant = &vars[0];
    let converted = pool(opts.jobs, &files, |f| {
        let mut f2 = FileCtx {
            rel: f.rel.clone(),
            bvh: f.bvh.clone(),
            bvh_hash: f.bvh_hash.clone(),
            size: f.size,
            dir: f.dir.clone(),
            all: Err(String::new()),
        };
        ctx.convert_all(&mut f2, all_variant);
        f2.all
    });
    for (f, a) in files.iter_mut().zip(converted) {
        if let Err(e) = &a {
            eprintln!("error: {}: {e}", f.rel);
        }
        f.all = a;
    }

    // Phase 2: every (file, variant), biggest files first so the pool's tail is short.
    let mut jobs: Vec<(usize, usize)> = (0..files.len())
        .flat_map(|fi| (0..vars.len()).map(move |vi| (fi, vi)))
        .collect();
    jobs.sort_by_key(|&(fi, vi)| (std::cmp::Reverse(files[fi].size), vi));
    let done = AtomicUsize::new(0);
    let total = jobs.len();
    let results = pool(opts.jobs, &jobs, |&(fi, vi)| {
        let (f, v) = (&files[fi], &vars[vi]);
        let m = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| ctx.job(f, v)))
            .unwrap_or_else(|_| Meas::fail(Status::Error, "internal panic"));
        let n = done.fetch_add(1, Ordering::SeqCst) + 1;
        let what = match m.status {
            Status::Ok => format!(
                "{} B, max {} %, mean {} %{}{}",
                m.bytes.unwrap_or(0),
                fmt_err(m.max_err().unwrap_or(f64::NAN)),
                fmt_err(m.mean_err().unwrap_or(f64::NAN)),
                if m.cached { " (cached)" } else { "" },
                if m.reason.is_empty() {
                    String::new()
                } else {
                    format!(" [{}]", m.reason)
                }
            ),
            Status::NotAvailable => format!("n/a ({})", m.reason),
            Status::Error => format!("ERROR {}", m.reason),
        };
        eprintln!("[{n}/{total}] {} {}: {what}", f.rel, v.id);
        m
    });
    let mut grid: Vec<Vec<Option<Meas>>> = vec![vec![None; vars.len()]; files.len()];
    for (&(fi, vi), m) in jobs.iter().zip(results) {
        grid[fi][vi] = Some(m);
    }
    let mut grid: Vec<Vec<Meas>> = grid
        .into_iter()
        .map(|row| row.into_iter().map(|m| m.expect("every job ran")).collect())
        .collect();

    // A variant the binary accepts on some files and rejects on others is an error there, not n/a.
    for (vi, v) in vars.iter().enumerate() {
        if v.optional && grid.iter().any(|row| row[vi].ok()) {
            for row in grid.iter_mut() {
                if row[vi].status == Status::NotAvailable {
                    row[vi].status = Status::Error;
                    row[vi].reason =
                        format!("failed here but works on other files: {}", row[vi].reason);
                }
            }
        }
    }
    for (vi, v) in vars.iter().enumerate() {
        let na: Vec<&Meas> = grid
            .iter()
            .map(|row| &row[vi])
            .filter(|m| m.status == Status::NotAvailable)
            .collect();
        if let Some(m) = na.first() {
            eprintln!(
                "note: variant {} is n/a on {} file(s): {}",
                v.id,
                na.len(),
                m.reason
            );
        }
    }
    let cached = grid.iter().flatten().filter(|m| m.cached).count();
    let elapsed = started.elapsed().as_secs_f64();

    let exe = PathBuf::from(&args[0]);
    let is_example = exe
        .parent()
        .and_then(Path::file_name)
        .is_some_and(|n| n == "examples");
    let mut command = if is_example {
        "cargo run --release --example size-table --".to_string()
    } else {
        shell_quote(&args[0])
    };
    for a in &args[1..] {
        command.push(' ');
        command.push_str(&shell_quote(a));
    }
    let info = RunInfo {
        command,
        date,
        versions,
        elapsed,
        cached,
        only: opts.only.clone(),
        corpus: opts.corpus.display().to_string(),
        provenance,
    };
    let md = render_md(&info, &files, &vars, &grid);
    let csv = render_csv(&files, &vars, &grid);
    fs::write(opts.out.join("SIZE.md"), md)?;
    fs::write(opts.out.join("size.csv"), csv)?;
    let errors = grid
        .iter()
        .flatten()
        .filter(|m| m.status == Status::Error)
        .count();
    eprintln!(
        "wrote {} and {} in {:.0} s ({} of {} measurements from the cache, {} error cells)",
        opts.out.join("SIZE.md").display(),
        opts.out.join("size.csv").display(),
        elapsed,
        cached,
        total,
        errors
    );
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Output

struct RunInfo {
    command: String,
    date: String,
    versions: Vec<(String, String)>,
    elapsed: f64,
    cached: usize,
    only: Vec<String>,
    corpus: String,
    /// Commit and binary the table was made with.
    provenance: String,
}

fn fmt_err(v: f64) -> String {
    if v.is_nan() {
        "?".into()
    } else if v == 0.0 {
        "0".into()
    } else if v >= 100.0 {
        format!("{v:.0}")
    } else if v >= 10.0 {
        format!("{v:.1}")
    } else if v >= 1.0 {
        format!("{v:.2}")
    } else if v >= 0.001 {
        let d = (2 - v.log10().floor() as i32) as usize;
        format!("{v:.d$}")
    } else {
        format!("{v:.1e}")
    }
}

fn cell(m: &Meas, f: impl Fn(&Meas) -> String) -> String {
    match m.status {
        Status::Ok => f(m),
        Status::NotAvailable => "n/a".into(),
        Status::Error => "error".into(),
    }
}

/// Per variant over all files: ok count, sum of bytes, max of max_err, mean of mean_err.
struct Totals {
    ok: usize,
    na: usize,
    bytes: u64,
    max: f64,
    mean: f64,
}

fn totals(grid: &[Vec<Meas>], vi: usize) -> Totals {
    let col: Vec<&Meas> = grid.iter().map(|r| &r[vi]).collect();
    let ok: Vec<&&Meas> = col.iter().filter(|m| m.ok()).collect();
    let n = ok.len().max(1) as f64;
    Totals {
        ok: ok.len(),
        na: col
            .iter()
            .filter(|m| m.status == Status::NotAvailable)
            .count(),
        bytes: ok.iter().filter_map(|m| m.size()).sum(),
        max: ok.iter().filter_map(|m| m.max_err()).fold(0.0, f64::max),
        mean: ok.iter().filter_map(|m| m.mean_err()).sum::<f64>() / n,
    }
}

/// "core", "KHR_mesh_quantization", "mixed: ..." over the files a variant produced.
fn ext_label(grid: &[Vec<Meas>], vi: usize) -> (String, bool) {
    let mut sets: BTreeMap<String, usize> = BTreeMap::new();
    for r in grid {
        if r[vi].bytes.is_some() && r[vi].status != Status::NotAvailable {
            *sets.entry(r[vi].ext_required.join(", ")).or_default() += 1;
        }
    }
    let core = sets.keys().all(|k| k.is_empty());
    let label = match sets.len() {
        0 => "–".to_string(),
        1 => {
            let k = sets.keys().next().cloned().unwrap_or_default();
            if k.is_empty() {
                "none (core glTF)".into()
            } else {
                format!("`{k}`")
            }
        }
        _ => sets
            .iter()
            .map(|(k, n)| {
                format!(
                    "{} ({n} files)",
                    if k.is_empty() {
                        "none".into()
                    } else {
                        format!("`{k}`")
                    }
                )
            })
            .collect::<Vec<_>>()
            .join("; "),
    };
    (label, core && !sets.is_empty())
}

/// Like-for-like classes of the summary: core glTF files against core glTF files, meshopt
/// against meshopt.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Kind {
    Core,
    Meshopt,
}

impl Kind {
    const ALL: [Kind; 2] = [Kind::Core, Kind::Meshopt];
    fn name(self) -> &'static str {
        match self {
            Kind::Core => "core",
            Kind::Meshopt => "meshopt",
        }
    }
    fn of(self, m: &Meas) -> bool {
        match self {
            Kind::Core => m.core(),
            Kind::Meshopt => m.meshopt(),
        }
    }
    /// Our `--keys bounded` variant of this kind at a bound.
    fn ours(self, bound: &str) -> String {
        match self {
            Kind::Core => format!("b{bound}"),
            Kind::Meshopt => format!("b{bound}+mo"),
        }
    }
}

/// One file at one bound and kind: our bounded output vs the smallest peer output of the same
/// kind whose oracle max error is within the bound.
struct Duel<'a> {
    ours: Option<&'a Meas>,
    best: Option<(&'a Variant, &'a Meas)>,
    /// Our output exists, is of the right kind and within the bound.
    ours_valid: bool,
}

impl Duel<'_> {
    /// Our bytes / the best peer's bytes.
    fn ratio(&self) -> Option<f64> {
        let o = self.ours.and_then(Meas::size)?;
        let p = self.best.and_then(|(_, m)| m.size())?;
        (o > 0 && p > 0).then(|| o as f64 / p as f64)
    }
    /// Ours is valid and smaller than every peer output of its kind within the bound (also
    /// when no peer output meets the bound).
    fn win(&self) -> bool {
        self.ours_valid && self.ratio().map_or(self.best.is_none(), |r| r < 1.0)
    }
}

fn duel<'a>(vars: &'a [Variant], row: &'a [Meas], bound: &str, kind: Kind) -> Duel<'a> {
    let limit: f64 = bound.parse().unwrap_or(0.0);
    let within = |m: &Meas| m.max_err().is_some_and(|e| e <= limit);
    let ours = vars
        .iter()
        .position(|v| v.id == kind.ours(bound))
        .map(|vi| &row[vi]);
    let best = vars
        .iter()
        .zip(row)
        .filter(|(v, m)| v.is_peer() && within(m) && kind.of(m) && m.animations > 0)
        .min_by_key(|(_, m)| m.size().unwrap_or(u64::MAX));
    Duel {
        ours,
        best,
        ours_valid: ours.is_some_and(|m| within(m) && kind.of(m)),
    }
}

/// Summary of one bound and kind over all files.
#[derive(Default)]
struct Agg {
    files: usize,
    wins: usize,
    /// Ours valid, and no peer output of the kind meets the bound.
    no_peer: usize,
    /// Ours valid and a peer output meets the bound: the ratio counts.
    compared: usize,
    smaller: usize,
    /// Ours missing, failed, over the bound or of the wrong kind (never a win).
    invalid: usize,
    log_sum: f64,
    ours_bytes: u64,
    peer_bytes: u64,
}

impl Agg {
    fn add(&mut self, d: &Duel) {
        self.files += 1;
        self.wins += usize::from(d.win());
        if !d.ours_valid {
            self.invalid += 1;
            return;
        }
        match d.ratio() {
            Some(r) => {
                self.compared += 1;
                self.smaller += usize::from(r < 1.0);
                self.log_sum += r.ln();
                self.ours_bytes += d.ours.and_then(Meas::size).unwrap_or(0);
                self.peer_bytes += d.best.and_then(|(_, m)| m.size()).unwrap_or(0);
            }
            None => self.no_peer += 1,
        }
    }
    fn geomean(&self) -> String {
        if self.compared == 0 {
            "–".into()
        } else {
            format!("{:.3}", (self.log_sum / self.compared as f64).exp())
        }
    }
    fn sums(&self) -> String {
        if self.compared == 0 {
            "– | –".into()
        } else {
            format!(
                "{} | {} ({:.3})",
                self.ours_bytes,
                self.peer_bytes,
                self.ours_bytes as f64 / self.peer_bytes.max(1) as f64
            )
        }
    }
}

fn meas_brief(m: &Meas) -> String {
    format!(
        "{} B ({} %)",
        m.bytes.unwrap_or(0),
        fmt_err(m.max_err().unwrap_or(f64::NAN))
    )
}

fn render_md(info: &RunInfo, files: &[FileCtx], vars: &[Variant], grid: &[Vec<Meas>]) -> String {
    let mut s = String::new();
    let n = files.len();
    let core_of: Vec<bool> = (0..vars.len()).map(|vi| ext_label(grid, vi).1).collect();
    // Column header: variant id, with * when it needs an extension.
    let head = |vi: usize| -> String {
        let any = grid
            .iter()
            .any(|r| r[vi].bytes.is_some() && r[vi].status != Status::NotAvailable);
        if any && !core_of[vi] {
            format!("{}\\*", vars[vi].id)
        } else {
            vars[vi].id.clone()
        }
    };

    let _ = writeln!(
        s,
        "# Output size and error: bvh2gltf vs glTF-Transform and gltfpack\n"
    );
    let _ = writeln!(
        s,
        "<!-- Generated file: edit examples/size-table.rs and rerun, do not edit by hand. -->\n"
    );
    let _ = writeln!(
        s,
        "Regenerated on {} by (from the project root):\n\n    {}\n",
        info.date, info.command
    );
    let _ = writeln!(s, "Made with {}.\n", info.provenance);
    let vers: Vec<String> = info
        .versions
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    let _ = writeln!(s, "Tools: {}.\n", vers.join(", "));
    let filter = if info.only.is_empty() {
        String::new()
    } else {
        format!(
            " (only paths containing {})",
            info.only
                .iter()
                .map(|o| format!("`{o}`"))
                .collect::<Vec<_>>()
                .join(" or ")
        )
    };
    let _ = writeln!(
        s,
        "Corpus: {n} BVH files under `{}`{filter}. The run took {:.0} s; {} of {} measurements came from the cache.\n",
        info.corpus,
        info.elapsed,
        info.cached,
        n * vars.len()
    );
    let _ = writeln!(
        s,
        "Every output, ours and the peers', is measured by the same independent checker, `oracle` \
         (three.js BVHLoader vs GLTFLoader, every BVH frame): **error %** = world-space joint \
         position distance / rest-pose height × 100 over all joints, End Sites and frames, with \
         `--scale` taken from our `--keys all` report. **bytes** = size of the whole .glb. The \
         peers are always fed our `--keys all` output. `n/a` = the binary does not support the \
         variant (yet); `error` = a tool run failed (see the list at the end and the CSV). \
         Every measurement, including validator results, is in `size.csv` beside this file.\n"
    );

    // Headline summary.
    let summary: Vec<[Agg; 2]> = BOUNDS
        .iter()
        .map(|b| {
            Kind::ALL.map(|kind| {
                let mut a = Agg::default();
                for row in grid {
                    a.add(&duel(vars, row, b, kind));
                }
                a
            })
        })
        .collect();
    let peers_of = |kind: Kind| -> String {
        let ids: Vec<String> = vars
            .iter()
            .enumerate()
            .filter(|(vi, v)| v.is_peer() && grid.iter().any(|r| r[*vi].ok() && kind.of(&r[*vi])))
            .map(|(_, v)| format!("`{}`", v.id))
            .collect();
        if ids.is_empty() {
            "none".into()
        } else {
            ids.join(", ")
        }
    };
    let _ = writeln!(s, "## Summary\n");
    let _ = writeln!(
        s,
        "Per bound and kind, like for like: our `--keys bounded --tolerance B%` output (core) and \
         the same with `--compress meshopt` (meshopt) against every peer output of the same kind \
         whose oracle max error is ≤ B %. **core** = no extension needed to play it: \
         `extensionsRequired` empty, or only `KHR_mesh_quantization` in a file without meshes \
         (gltfpack declares it on every output; it only concerns mesh attributes, and the \
         animation data it writes, normalized-short rotations, is core glTF); **meshopt** = \
         requires `EXT_meshopt_compression`. Peer variants of each kind in this run: core {}; \
         meshopt {}. **Ours smaller** = our file is \
         within the bound, of the kind, and smaller than every peer output of the kind within \
         the bound (including files where none is). Bytes and geomean ratio ours / smallest such \
         peer are over the files where a peer output meets the bound. A peer output counts only \
         if it keeps the animation: gltfpack drops an animation in which nothing moves (a \
         one-frame pose) unless given `-ac`, and its file then has no clip to play; those \
         outputs are listed below the next list.\n",
        peers_of(Kind::Core),
        peers_of(Kind::Meshopt)
    );
    let _ = writeln!(
        s,
        "| bound | kind | ours smaller (of {n}) | no peer within the bound | ours over the bound / failed | compared files | bytes ours \\| best peer (ratio) | geomean ratio |"
    );
    let _ = writeln!(s, "|--:|---|--:|--:|--:|--:|--:|--:|");
    for (b, aggs) in BOUNDS.iter().zip(&summary) {
        for (kind, a) in Kind::ALL.iter().zip(aggs) {
            let _ = writeln!(
                s,
                "| {b} % | {} | **{}** | {} | {} | {} | {} | **{}** |",
                kind.name(),
                a.wins,
                a.no_peer,
                a.invalid,
                a.compared,
                a.sums().replace(" | ", " \\| "),
                a.geomean()
            );
        }
    }
    // The same geomeans over the larger files only: the part of a file every converter writes
    // alike (nodes and their names, the skin and its inverse bind matrices, the JSON around the
    // accessors) is most of a small file.
    let _ = writeln!(
        s,
        "\nThe geomean ratio over the compared files whose best peer output is at least the given \
         size (files in parentheses): a small file is mostly what every converter writes alike \
         (nodes and their names, the skin and its inverse bind matrices, the JSON around the \
         accessors), so its ratio stays near 1 whatever the keys.\n"
    );
    let _ = writeln!(
        s,
        "| bound | kind | {} |",
        SIZE_CLASSES
            .iter()
            .map(|&b| format!("best peer ≥ {} kB", b / 1000))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(s, "|--:|---|{}", "--:|".repeat(SIZE_CLASSES.len()));
    for b in BOUNDS {
        for kind in Kind::ALL {
            let cells: Vec<String> = SIZE_CLASSES
                .iter()
                .map(|&least| {
                    let mut a = Agg::default();
                    for row in grid.iter() {
                        let d = duel(vars, row, b, kind);
                        if d.best
                            .and_then(|(_, m)| m.size())
                            .is_some_and(|p| p >= least)
                        {
                            a.add(&d);
                        }
                    }
                    format!("{} ({})", a.geomean(), a.compared)
                })
                .collect();
            let _ = writeln!(s, "| {b} % | {} | {} |", kind.name(), cells.join(" | "));
        }
    }
    let _ = writeln!(s, "\nFiles where ours is **not** smaller (ratio ≥ 1: ours is as big or bigger; + % = how much bigger):\n");
    let mut losses = 0;
    for b in BOUNDS {
        for kind in Kind::ALL {
            for (fi, f) in files.iter().enumerate() {
                let d = duel(vars, &grid[fi], b, kind);
                if d.win() {
                    continue;
                }
                losses += 1;
                let id = kind.ours(b);
                let ours = match d.ours {
                    Some(m) if m.ok() && !d.ours_valid => {
                        format!(
                            "`{id}` {} is over the bound or not {}",
                            meas_brief(m),
                            kind.name()
                        )
                    }
                    Some(m) if m.ok() => format!("`{id}` {}", meas_brief(m)),
                    Some(m) => format!("`{id}` {}: {}", cell(m, |_| String::new()), m.reason),
                    None => format!("`{id}` not run"),
                };
                let peer = match (d.best, d.ratio()) {
                    (Some((v, m)), Some(r)) => format!(
                        " vs `{}` {}: ratio {r:.3} ({:+.1} %)",
                        v.id,
                        meas_brief(m),
                        (r - 1.0) * 100.0
                    ),
                    (Some((v, m)), None) => format!(" vs `{}` {}", v.id, meas_brief(m)),
                    (None, _) => " (no peer within the bound)".into(),
                };
                let _ = writeln!(s, "- ≤ {b} % {}: {} — {ours}{peer}", kind.name(), f.rel);
            }
        }
    }
    if losses == 0 {
        let _ = writeln!(s, "None.");
    }
    let clipless: Vec<String> = files
        .iter()
        .enumerate()
        .flat_map(|(fi, f)| {
            vars.iter()
                .zip(&grid[fi])
                .filter(|(v, m)| v.is_peer() && m.ok() && m.animations == 0)
                .map(move |(v, m)| format!("`{}` on {} ({})", v.id, f.rel, meas_brief(m)))
        })
        .collect();
    if !clipless.is_empty() {
        let _ = writeln!(
            s,
            "\nPeer outputs without the animation (not counted above): {}.",
            clipless.join("; ")
        );
    }
    let ours_issues = files
        .iter()
        .enumerate()
        .flat_map(|(fi, _)| vars.iter().zip(&grid[fi]))
        .filter(|(v, m)| !v.is_peer() && m.ok())
        .filter(|(_, m)| m.val.is_none_or(|[e, w, _, _]| e > 0 || w > 0))
        .count();
    let ours_ok = files
        .iter()
        .enumerate()
        .flat_map(|(fi, _)| vars.iter().zip(&grid[fi]))
        .filter(|(v, m)| !v.is_peer() && m.ok())
        .count();
    let _ = writeln!(
        s,
        "\nValidator on our {ours_ok} outputs: {}.\n",
        if ours_issues == 0 {
            "all errors=0 warnings=0".to_string()
        } else {
            format!("{ours_issues} with errors or warnings or not validated (listed below)")
        }
    );

    // Variants and totals.
    let _ = writeln!(s, "## Variants and totals\n");
    let _ = writeln!(s, "Variants marked \\* declare `extensionsRequired` in their output (which of them still count as core glTF is explained in the summary). Totals: sum of bytes, max over files of max error, mean over files of mean error.\n");
    let _ = writeln!(
        s,
        "| id | by | command | extensionsRequired | files | total bytes | max err % | mean err % |"
    );
    let _ = writeln!(s, "|---|---|---|---|--:|--:|--:|--:|");
    for (vi, v) in vars.iter().enumerate() {
        let t = totals(grid, vi);
        let (label, _) = ext_label(grid, vi);
        let (b, mx, mn) = if t.ok == 0 {
            let x = if t.na == n { "n/a" } else { "error" };
            (x.to_string(), x.to_string(), x.to_string())
        } else {
            let star = if t.ok < n { "†" } else { "" };
            (
                format!("{}{star}", t.bytes),
                fmt_err(t.max),
                fmt_err(t.mean),
            )
        };
        let _ = writeln!(
            s,
            "| {} | {} | `{}` | {} | {}/{n} | {b} | {mx} | {mn} |",
            head(vi),
            v.who,
            v.command(),
            label,
            t.ok
        );
    }
    let _ = writeln!(
        s,
        "\n† over the files that variant produced only (see the files column).\n"
    );

    // Per bound: one table of files.
    let _ = writeln!(s, "## Per bound: smallest file within the error bound\n");
    let _ = writeln!(
        s,
        "Per file: our output, the smallest peer output of the same kind within the bound (id, bytes, \
         oracle max error %) and the ratio ours / peer. ✗ marks our file when it is over the bound \
         or not of its column's kind (never a win, left out of the ratios). `none` = no peer output \
         of that kind meets the bound.\n"
    );
    for (b, aggs) in BOUNDS.iter().zip(&summary) {
        let _ = writeln!(s, "### max error ≤ {b} %\n");
        let _ = writeln!(s, "| file | ours core `b{b}` | best core peer | ratio | ours meshopt `b{b}+mo` | best meshopt peer | ratio |");
        let _ = writeln!(s, "|---|--:|--:|--:|--:|--:|--:|");
        for (fi, f) in files.iter().enumerate() {
            let _ = write!(s, "| {} ", f.rel);
            for kind in Kind::ALL {
                let d = duel(vars, &grid[fi], b, kind);
                let ours_cell = match d.ours {
                    Some(m) if m.ok() => {
                        let flag = if d.ours_valid { "" } else { " ✗" };
                        let kind_note = if kind.of(m) { "" } else { " (other kind)" };
                        format!("{}{flag}{kind_note}", meas_brief(m))
                    }
                    Some(m) => cell(m, |_| String::new()),
                    None => "n/a".into(),
                };
                let peer_cell = match d.best {
                    Some((v, m)) => format!("{} {}", v.id, meas_brief(m)),
                    None => "none".into(),
                };
                let ratio = match d.ratio() {
                    Some(r) if d.ours_valid => format!("{r:.3}"),
                    Some(r) => format!("({r:.3})"),
                    None => "–".into(),
                };
                let _ = write!(s, "| {ours_cell} | {peer_cell} | {ratio} ");
            }
            s.push_str("|\n");
        }
        let [a0, a1] = aggs;
        let row = |label: &str, f: &dyn Fn(&Agg) -> String| {
            format!("| **{label}** | | | {} | | | {} |\n", f(a0), f(a1))
        };
        s.push_str(&row("geomean ratio (compared files)", &|a| a.geomean()));
        s.push_str(&row(
            "ours smaller than every peer within the bound",
            &|a| format!("{} of {}", a.wins, a.files),
        ));
        s.push_str(&row("… of which no peer within the bound", &|a| {
            a.no_peer.to_string()
        }));
        s.push_str(&row("ours over the bound / failed (✗)", &|a| {
            a.invalid.to_string()
        }));
        let _ = writeln!(
            s,
            "| **bytes summed over compared files: ours, peer** | {} | | {} | |\n",
            a0.sums(),
            a1.sums()
        );
    }

    // Per-file tables.
    let table = |s: &mut String,
                 title: &str,
                 f: &dyn Fn(&Meas) -> String,
                 total: &dyn Fn(&Totals) -> String| {
        let _ = writeln!(s, "## {title}\n");
        let _ = write!(s, "| file |");
        for vi in 0..vars.len() {
            let _ = write!(s, " {} |", head(vi));
        }
        let _ = write!(s, "\n|---|");
        for _ in vars {
            s.push_str("--:|");
        }
        s.push('\n');
        for (fi, file) in files.iter().enumerate() {
            let _ = write!(s, "| {} |", file.rel);
            for m in &grid[fi] {
                let _ = write!(s, " {} |", cell(m, f));
            }
            s.push('\n');
        }
        let _ = write!(s, "| **total** |");
        for vi in 0..vars.len() {
            let t = totals(grid, vi);
            let c = if t.ok == 0 {
                if t.na == n {
                    "n/a".into()
                } else {
                    "error".into()
                }
            } else if t.ok < n {
                format!("{}†", total(&t))
            } else {
                total(&t)
            };
            let _ = write!(s, " **{c}** |");
        }
        s.push_str("\n\n");
    };
    table(
        &mut s,
        "Bytes",
        &|m| m.bytes.unwrap_or(0).to_string(),
        &|t| t.bytes.to_string(),
    );
    table(
        &mut s,
        "Max error % (oracle)",
        &|m| fmt_err(m.max_err().unwrap_or(f64::NAN)),
        &|t| fmt_err(t.max),
    );
    table(
        &mut s,
        "Mean error % (oracle)",
        &|m| fmt_err(m.mean_err().unwrap_or(f64::NAN)),
        &|t| fmt_err(t.mean),
    );

    // Validator, matching, failures.
    let _ = writeln!(s, "## Validator and joint matching\n");
    let mut issues = Vec::new();
    let mut validated = 0;
    for (fi, f) in files.iter().enumerate() {
        for (vi, v) in vars.iter().enumerate() {
            let m = &grid[fi][vi];
            if !m.ok() {
                continue;
            }
            match m.val {
                Some([e, w, _, _]) => {
                    validated += 1;
                    if e > 0 || w > 0 {
                        issues.push(format!(
                            "- {} `{}`: validator errors={e} warnings={w}",
                            f.rel, v.id
                        ));
                    }
                }
                None => issues.push(format!(
                    "- {} `{}`: validator did not run: {}",
                    f.rel, v.id, m.reason
                )),
            }
            for k in ["joints", "end_sites"] {
                if let Some((a, b)) = m.oracle.get(k).and_then(|x| x.split_once('/')) {
                    if a != b {
                        issues.push(format!(
                            "- {} `{}`: oracle matched {k} {a}/{b}",
                            f.rel, v.id
                        ));
                    }
                }
            }
        }
    }
    let _ = writeln!(
        s,
        "{validated} outputs validated with the Khronos glTF-Validator. {}\n",
        if issues.is_empty() {
            "All have errors=0 warnings=0 and all joints and End Sites matched."
        } else {
            "Exceptions:"
        }
    );
    for i in issues {
        let _ = writeln!(s, "{i}");
    }
    let failures: Vec<String> = files
        .iter()
        .enumerate()
        .flat_map(|(fi, f)| {
            vars.iter()
                .enumerate()
                .filter(move |&(vi, _)| grid[fi][vi].status == Status::Error)
                .map(move |(vi, v)| format!("- {} `{}`: {}", f.rel, v.id, grid[fi][vi].reason))
        })
        .collect();
    let _ = writeln!(s, "\n## Failed runs\n");
    if failures.is_empty() {
        let _ = writeln!(s, "None.");
    }
    for f in failures {
        let _ = writeln!(s, "{f}");
    }
    let na: Vec<String> = vars
        .iter()
        .enumerate()
        .filter_map(|(vi, v)| {
            grid.iter()
                .map(|r| &r[vi])
                .find(|m| m.status == Status::NotAvailable)
                .map(|m| format!("- `{}`: {}", v.id, m.reason))
        })
        .collect();
    if !na.is_empty() {
        let _ = writeln!(s, "\nNot available with this binary:\n");
        for x in na {
            let _ = writeln!(s, "{x}");
        }
    }
    s
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn render_csv(files: &[FileCtx], vars: &[Variant], grid: &[Vec<Meas>]) -> String {
    let oracle_cols = [
        "max_err_pct",
        "mean_err_pct",
        "p99_err_pct",
        "aligned_max_err_pct",
        "aligned_mean_err_pct",
        "keys",
        "distinct_times",
        "joints",
        "end_sites",
        "frames",
        "height",
        "scale",
    ];
    let mut s = String::from(
        "file,variant,by,command,status,reason,bytes,core,extensions_required,extensions_used",
    );
    for c in oracle_cols {
        s.push(',');
        s.push_str(c);
    }
    s.push_str(",val_errors,val_warnings,val_infos,val_hints\n");
    for (fi, f) in files.iter().enumerate() {
        for (vi, v) in vars.iter().enumerate() {
            let m = &grid[fi][vi];
            let status = match m.status {
                Status::Ok => "ok",
                Status::NotAvailable => "n/a",
                Status::Error => "error",
            };
            let has_file = m.bytes.is_some();
            let mut row = vec![
                f.rel.clone(),
                v.id.clone(),
                v.who.to_string(),
                v.command(),
                status.to_string(),
                m.reason.clone(),
                m.bytes.map(|b| b.to_string()).unwrap_or_default(),
                if has_file {
                    m.core().to_string()
                } else {
                    String::new()
                },
                m.ext_required.join(";"),
                m.ext_used.join(";"),
            ];
            row.extend(
                oracle_cols
                    .iter()
                    .map(|c| m.oracle.get(*c).cloned().unwrap_or_default()),
            );
            row.extend((0..4).map(|i| m.val.map(|v| v[i].to_string()).unwrap_or_default()));
            let line: Vec<String> = row.iter().map(|x| csv_field(x)).collect();
            s.push_str(&line.join(","));
            s.push('\n');
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_errors() {
        assert_eq!(fmt_err(0.5), "0.500");
        assert_eq!(fmt_err(0.00721448), "0.00721");
        assert_eq!(fmt_err(1.0912), "1.09");
        assert_eq!(fmt_err(0.0), "0");
        assert_eq!(fmt_err(3.2e-7), "3.2e-7");
    }

    #[test]
    fn reads_glb_extensions() {
        let json =
            br#"{"asset":{"version":"2.0"},"extensionsRequired":["KHR_mesh_quantization"]}  "#;
        let mut glb = b"glTF".to_vec();
        glb.extend(2u32.to_le_bytes());
        glb.extend(((20 + json.len()) as u32).to_le_bytes());
        glb.extend((json.len() as u32).to_le_bytes());
        glb.extend(b"JSON");
        glb.extend(json);
        assert_eq!(
            json_strings(&gltf_json(&glb).unwrap(), "extensionsRequired"),
            vec!["KHR_mesh_quantization"]
        );
    }

    #[test]
    fn hash_is_stable_and_field_separated() {
        assert_ne!(
            Fnv::new().field("ab").field("c").hex(),
            Fnv::new().field("a").field("bc").hex()
        );
        assert_eq!(hash_of(b"x"), hash_of(b"x"));
    }

    #[test]
    fn utc_date_is_sane() {
        assert!(utc_now().starts_with("20"));
    }

    #[test]
    fn mesh_quantization_without_meshes_is_core() {
        let mut m = Meas::fail(Status::Ok, "");
        m.ext_required = vec![MESH_QUANTIZATION.into()];
        assert!(m.core() && !m.meshopt());
        m.meshes = 1;
        assert!(!m.core());
        m.meshes = 0;
        m.ext_required.push("EXT_meshopt_compression".into());
        assert!(!m.core() && m.meshopt());
    }

    #[test]
    fn cache_roundtrip() {
        let mut m = Meas::fail(Status::Ok, "");
        m.bytes = Some(10);
        m.oracle.insert("max_err_pct".into(), "0.1".into());
        m.val = Some([0, 1, 2, 3]);
        let back = Meas::from_json(&m.to_json()).unwrap();
        assert_eq!(back.bytes, Some(10));
        assert_eq!(back.max_err(), Some(0.1));
        assert_eq!(back.val, Some([0, 1, 2, 3]));
    }
}
