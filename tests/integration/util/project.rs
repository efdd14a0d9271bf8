//! Helpers for the pipeline tests: a temporary project folder (pipeline.toml, an input tree made
//! of the project's samples), the real binary, and polling with a deadline.

use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::{Duration, Instant};

/// A temporary project: `pipeline.toml`, inputs below `in/`, outputs below `out/`.
pub struct Project {
    dir: tempfile::TempDir,
}

/// The configuration most tests start from.
pub const CONFIG: &str = "[input]\nroots = [\"in\"]\n\n[output]\nroot = \"out\"\n";

impl Project {
    /// An empty project with [`CONFIG`].
    pub fn new() -> Project {
        let p = Project {
            dir: tempfile::tempdir().expect("temp dir"),
        };
        std::fs::create_dir_all(p.path("in")).expect("in/");
        p.config(CONFIG);
        p
    }

    /// A path inside the project.
    pub fn path(&self, rel: &str) -> PathBuf {
        self.dir.path().join(rel)
    }

    /// The project folder.
    pub fn root(&self) -> &Path {
        self.dir.path()
    }

    /// Writes `pipeline.toml`.
    pub fn config(&self, text: &str) {
        std::fs::write(self.path("pipeline.toml"), text).expect("write pipeline.toml");
    }

    /// Writes a file (creating folders).
    pub fn write(&self, rel: &str, bytes: &[u8]) {
        let p = self.path(rel);
        std::fs::create_dir_all(p.parent().expect("parent")).expect("mkdir");
        std::fs::write(p, bytes).expect("write");
    }

    /// Copies a sample (`walk`, `wave`, `jump`, ...) to `rel`.
    pub fn sample(&self, name: &str, rel: &str) {
        self.write(rel, &sample(name));
    }

    /// Runs the binary with `args` in the project folder.
    pub fn run(&self, args: &[&str]) -> Output {
        super::bin()
            .args(args)
            .current_dir(self.root())
            .output()
            .expect("run bvh2gltf")
    }

    /// Every file below `out/` with this extension, relative to `out/`, sorted.
    pub fn outputs(&self, ext: &str) -> Vec<String> {
        let out = self.path("out");
        let mut v: Vec<String> = walkdir::WalkDir::new(&out)
            .into_iter()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_type().is_file())
            .filter(|e| e.path().extension().is_some_and(|x| x == ext))
            .map(|e| {
                e.path()
                    .strip_prefix(&out)
                    .expect("below out")
                    .to_string_lossy()
                    .replace('\\', "/")
            })
            .collect();
        v.sort();
        v
    }

    /// Modification time of a file.
    pub fn mtime(&self, rel: &str) -> std::time::SystemTime {
        std::fs::metadata(self.path(rel))
            .and_then(|m| m.modified())
            .expect("mtime")
    }
}

/// The bytes of a project sample.
pub fn sample(name: &str) -> Vec<u8> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("samples")
        .join(format!("{name}.bvh"));
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Stdout and stderr of a run, for assertions and failure messages.
pub fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// The JSON values a run printed on standard output, one per non-empty line
/// (`convert --report json` prints one report per clip).
pub fn json_lines(o: &Output) -> Vec<serde_json::Value> {
    o.stdout
        .split(|&b| b == b'\n')
        .filter(|l| !l.is_empty())
        .map(|l| serde_json::from_slice(l).unwrap())
        .collect()
}

/// Polls `f` every 20 ms until it is true or `limit` has passed; returns whether it became true.
pub fn wait_for(limit: Duration, mut f: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + limit;
    loop {
        if f() {
            return true;
        }
        if Instant::now() >= end {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// True when the glTF at `path` loads with the runtime (the `gltf` crate) and has an animation.
pub fn loads(path: &Path) -> bool {
    bvh2gltf_runtime::Rig::load(path).is_ok_and(|r| !r.channels.is_empty())
}

/// The animation length of an output, in seconds (None when it does not load).
pub fn duration(path: &Path) -> Option<f64> {
    bvh2gltf_runtime::Rig::load(path).ok().map(|r| r.duration())
}
