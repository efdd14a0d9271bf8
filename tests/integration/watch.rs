//! `watch` through the real binary: outputs follow created, changed (including half-written),
//! renamed and deleted inputs within seconds, a bad file never stops it, Ctrl-C stops it cleanly.

use std::io::Write;
use std::process::{Child, Stdio};
use std::time::Duration;

use crate::util;
use crate::util::project::{self, duration, loads, sample, Project};

/// How long an output may take to follow its input.
const FOLLOW: Duration = Duration::from_secs(10);

/// A running `watch`, its log in a file, killed if the test fails half-way.
struct Watcher {
    child: Option<Child>,
    log: std::path::PathBuf,
}

impl Watcher {
    fn start(p: &Project) -> Watcher {
        let log = p.path("watch.log");
        let child = util::bin()
            .args(["watch", "--settle-ms", "200", "--jobs", "2"])
            .current_dir(p.root())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap();
        let w = Watcher {
            child: Some(child),
            log,
        };
        assert!(
            project::wait_for(FOLLOW, || w.log().contains("watching in -> out")),
            "watch did not start:\n{}",
            w.log()
        );
        w
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    fn alive(&mut self) -> bool {
        self.child
            .as_mut()
            .is_some_and(|c| c.try_wait().ok().flatten().is_none())
    }

    fn follows(&self, what: &str, f: impl FnMut() -> bool) {
        assert!(project::wait_for(FOLLOW, f), "{what}; log:\n{}", self.log());
    }
}

impl Drop for Watcher {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn near(d: Option<f64>, frames: usize) -> bool {
    d.is_some_and(|d| (d - (frames - 1) as f64 / 30.0).abs() < 1e-3)
}

#[test]
fn outputs_follow_the_inputs_and_ctrl_c_stops_cleanly() {
    let p = Project::new();
    p.sample("walk", "in/walk.bvh");
    let mut w = Watcher::start(&p);
    // The initial build.
    assert!(loads(&p.path("out/walk.glb")), "{}", w.log());

    // Create, in a new folder.
    p.sample("wave", "in/sub/wave.bvh");
    w.follows("a new file is converted", || {
        loads(&p.path("out/sub/wave.glb"))
    });

    // Modify: walk (90 frames) becomes jump (60 frames).
    p.sample("jump", "in/walk.bvh");
    w.follows("a changed file is converted again", || {
        near(duration(&p.path("out/walk.glb")), 60)
    });

    // A file written in two halves with a pause: no output until it is whole, and then the whole.
    let whole = sample("wave");
    let (first, second) = whole.split_at(whole.len() / 2);
    let mut f = std::fs::File::create(p.path("in/half.bvh")).unwrap();
    f.write_all(first).unwrap();
    f.flush().unwrap();
    let early = project::wait_for(Duration::from_millis(800), || {
        p.path("out/half.glb").exists()
    });
    assert!(
        !early,
        "a half-written file produced an output; log:\n{}",
        w.log()
    );
    f.write_all(second).unwrap();
    f.flush().unwrap();
    drop(f);
    w.follows("the completed file is converted", || {
        near(duration(&p.path("out/half.glb")), 90)
    });
    let half_failures = w.log().matches("FAILED in/half.bvh").count();
    assert!(half_failures <= 1, "reported more than once:\n{}", w.log());

    // A bad file: reported once, the watcher keeps going.
    p.write(
        "in/bad.bvh",
        b"HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 zero\n}\n",
    );
    w.follows("the bad file is reported", || {
        w.log().contains("FAILED in/bad.bvh")
    });
    assert!(w.log().contains("bad.bvh:4:"), "{}", w.log());
    p.write(
        "in/bad.bvh",
        b"HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 zero\n}\n",
    );
    p.sample("walk", "in/after_bad.bvh");
    w.follows("files after the bad one are still converted", || {
        loads(&p.path("out/after_bad.glb"))
    });
    assert_eq!(
        w.log().matches("FAILED in/bad.bvh").count(),
        1,
        "the same bytes are reported once:\n{}",
        w.log()
    );
    assert!(!p.path("out/bad.glb").exists());
    assert!(w.alive(), "watch exited on a bad file:\n{}", w.log());

    // Rename: the output follows the new name.
    std::fs::rename(p.path("in/sub/wave.bvh"), p.path("in/sub/wave2.bvh")).unwrap();
    w.follows("a renamed file moves its output", || {
        loads(&p.path("out/sub/wave2.glb")) && !p.path("out/sub/wave.glb").exists()
    });

    // Delete.
    std::fs::remove_file(p.path("in/walk.bvh")).unwrap();
    w.follows("a deleted file removes its output", || {
        !p.path("out/walk.glb").exists()
    });
    assert!(w.alive(), "{}", w.log());

    // Ctrl-C (SIGINT): exits 0, says so, leaves a manifest of exactly what is there.
    let mut child = w.child.take().unwrap();
    let pid = child.id().to_string();
    let sent = std::process::Command::new("kill")
        .args(["-INT", &pid])
        .status()
        .unwrap();
    assert!(sent.success());
    let mut status = None;
    assert!(
        project::wait_for(FOLLOW, || {
            status = child.try_wait().unwrap();
            status.is_some()
        }),
        "watch did not stop on SIGINT"
    );
    assert_eq!(status.unwrap().code(), Some(0), "{}", w.log());
    assert!(w.log().contains("stopped watching"), "{}", w.log());
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(p.path("out/.bvh2gltf-manifest.json")).unwrap())
            .unwrap();
    let keys: Vec<&String> = m["entries"].as_object().unwrap().keys().collect();
    assert_eq!(keys, ["after_bad.glb", "half.glb", "sub/wave2.glb"]);
    assert_eq!(
        p.outputs("glb"),
        ["after_bad.glb", "half.glb", "sub/wave2.glb"]
    );
    // And everything it built is up to date for `check` (bad.bvh still fails, as it should).
    let o = p.run(&["check"]);
    let (out, _) = project::text(&o);
    assert!(
        out.contains("check: 3 passed, 1 failed of 4 assets"),
        "{out}"
    );
}

#[test]
fn an_input_never_overwrites_the_output_of_another_that_exists() {
    let p = Project::new();
    p.sample("walk", "in/walk.bvh");
    let mut w = Watcher::start(&p);
    let walk = std::fs::read(p.path("out/walk.glb")).unwrap();

    // A second input for the same output: refused and reported, the output left alone.
    p.sample("jump", "in/walk.BVH");
    w.follows("the clash is reported", || {
        w.log().contains(
            "FAILED in/walk.BVH: 2 inputs would write the same output `walk.glb` (in/walk.BVH, in/walk.bvh)",
        )
    });
    // Changed again, then another file as a marker that the watcher went on past it.
    p.sample("wave", "in/walk.BVH");
    std::thread::sleep(Duration::from_millis(600));
    p.sample("wave", "in/marker.bvh");
    w.follows("later files are converted", || {
        loads(&p.path("out/marker.glb"))
    });
    assert_eq!(
        std::fs::read(p.path("out/walk.glb")).unwrap(),
        walk,
        "overwritten; log:\n{}",
        w.log()
    );
    assert_eq!(
        w.log().matches("FAILED in/walk.BVH").count(),
        1,
        "reported once:\n{}",
        w.log()
    );
    assert!(!w.log().contains("built in/walk.BVH"), "{}", w.log());

    // The first one gone: its output goes, and the held-back one is converted (wave: 90 frames).
    std::fs::remove_file(p.path("in/walk.bvh")).unwrap();
    w.follows("the held-back input is converted", || {
        w.log().contains("built in/walk.BVH -> out/walk.glb")
            && near(duration(&p.path("out/walk.glb")), 90)
    });
    assert!(w.alive(), "{}", w.log());
    // The manifest is saved after the conversion is logged: wait for it before the kill.
    w.follows("the manifest records the held-back input", || {
        std::fs::read(p.path("out/.bvh2gltf-manifest.json"))
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
            .is_some_and(|m| {
                m["entries"]["walk.glb"]["input"]
                    .as_str()
                    .is_some_and(|i| i.ends_with("walk.BVH"))
            })
    });
    drop(w);

    // What watch left is what build would make: nothing to do, nothing stale, check passes.
    let o = p.run(&["build"]);
    let (_, err) = project::text(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        err.contains("nothing to do: 2 of 2 outputs up to date"),
        "{err}"
    );
    assert_eq!(p.run(&["check"]).status.code(), Some(0));
}

/// `watch` takes the output root's lock per batch of work, never while idle, and works on the
/// manifest as a `build` beside it left it: a file the watcher converts while a `build --force`
/// runs stays in the manifest (the last save used to win and drop it), and a further build is a
/// no-op.
#[test]
fn watch_beside_build_loses_no_manifest_entries_and_holds_no_lock_when_idle() {
    let p = Project::new();
    for k in 0..40 {
        for name in ["walk", "wave", "jump", "mixed_channels"] {
            p.sample(name, &format!("in/d{}/{name}_{k}.bvh", k % 5));
        }
    }
    let big = crate::pipeline::big_clip();
    for k in 0..3 {
        p.write(&format!("in/big/big_{k}.bvh"), &big);
    }
    let mut w = Watcher::start(&p);
    let out = p.path("out");
    let idle = bvh2gltf_pipeline::lock::OutputLock::try_acquire(&out).unwrap();
    assert!(idle.is_some(), "an idle watch holds the lock:\n{}", w.log());
    drop(idle);
    let force = crate::pipeline::forced_build_under_way(&p, &p.path("force.log"));
    crate::pipeline::put(&p, "in/new.bvh", &sample("wave"));
    assert!(force.wait_with_output().unwrap().status.success());
    w.follows(
        "the new file is converted and stays in the manifest",
        || loads(&p.path("out/new.glb")) && crate::pipeline::recorded(&p).contains_key("new.glb"),
    );
    assert!(w.alive());
    drop(w);
    let listed: Vec<String> = crate::pipeline::recorded(&p).into_keys().collect();
    let on_disk = p.outputs("glb");
    let unlisted: Vec<&String> = on_disk.iter().filter(|f| !listed.contains(f)).collect();
    assert!(
        unlisted.is_empty(),
        "outputs the manifest does not list: {unlisted:?}"
    );
    assert_eq!((listed.len(), on_disk.len()), (164, 164));
    let o = p.run(&["build"]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success() && err.contains("nothing to do"), "{err}");
}

/// `watch` follows edits of pipeline.toml: a new rule rebuilds the files it applies to (and
/// only those); a bad edit is reported, and the watcher goes on with the settings in force.
#[test]
fn watch_reloads_the_configuration_and_survives_a_bad_edit() {
    let p = Project::new();
    p.sample("walk", "in/walk.bvh");
    p.sample("wave", "in/a/wave.bvh");
    let mut w = Watcher::start(&p);
    let keys = |rel: &str| {
        bvh2gltf_runtime::Rig::load(&p.path(rel))
            .ok()
            .map(|r| r.channels[0].times.len())
    };
    assert!(keys("out/walk.glb").is_some_and(|k| k < 90), "{}", w.log());
    let wave_before = std::fs::read(p.path("out/a/wave.glb")).unwrap();
    p.config(&format!(
        "{}\n[[rule]]\nglob = \"walk.bvh\"\nkeys = \"all\"\n",
        project::CONFIG
    ));
    // The log line of a conversion comes after its output is in place: wait for both.
    w.follows("the new rule applies", || {
        keys("out/walk.glb") == Some(90) && w.log().contains("(settings changed: keys")
    });
    assert!(
        w.log().contains("pipeline.toml changed: reloaded"),
        "{}",
        w.log()
    );
    assert_eq!(
        std::fs::read(p.path("out/a/wave.glb")).unwrap(),
        wave_before
    );
    // A bad edit: reported, and the watcher goes on with the settings in force.
    p.config(&format!("{}\n[convert]\nthreshhold = 3\n", project::CONFIG));
    w.follows("the bad edit is reported", || {
        w.log().contains("unknown key") && w.log().contains("going on with the settings in force")
    });
    p.sample("jump", "in/jump.bvh");
    w.follows("a new input is still converted", || {
        loads(&p.path("out/jump.glb"))
    });
    assert!(w.alive());
    assert_eq!(keys("out/walk.glb"), Some(90), "the rule still holds");
}

/// A symbolic link that is an input is followed: when its target (outside the roots, where no
/// event names the link) changes, the output follows.
#[cfg(unix)]
#[test]
fn watch_follows_the_target_of_a_linked_input() {
    let p = Project::new();
    p.sample("walk", "elsewhere/clip.bvh");
    std::os::unix::fs::symlink(p.path("elsewhere/clip.bvh"), p.path("in/linked.bvh")).unwrap();
    let w = Watcher::start(&p);
    assert!(near(duration(&p.path("out/linked.glb")), 90), "{}", w.log());
    // Replaced as editors do (a new file renamed over the old one), and written in place.
    p.sample("jump", "elsewhere/.clip.new");
    std::fs::rename(p.path("elsewhere/.clip.new"), p.path("elsewhere/clip.bvh")).unwrap();
    w.follows("the output follows the new target", || {
        near(duration(&p.path("out/linked.glb")), 60)
    });
    std::fs::write(p.path("elsewhere/clip.bvh"), sample("walk")).unwrap();
    w.follows("the output follows the target written in place", || {
        near(duration(&p.path("out/linked.glb")), 90)
    });
}

/// The clips of a `[[bundle]]` are watched as the bundle: a changed clip rebuilds the one file,
/// a new file its glob matches becomes a clip, and no clip gets an output of its own.
#[test]
fn watch_rebuilds_a_bundle_when_one_of_its_clips_changes() {
    let p = Project::new();
    p.sample("walk", "in/hero/walk.bvh");
    p.sample("wave", "in/hero/wave.bvh");
    p.config(&format!(
        "{}\n[[bundle]]\noutput = \"hero.glb\"\ninputs = [\"hero/*.bvh\"]\n",
        project::CONFIG
    ));
    let w = Watcher::start(&p);
    let hero = p.path("out/hero.glb");
    // the named animation's length (None while the file or the animation is not there)
    let length = |name: &str| -> Option<f64> {
        let bytes = std::fs::read(&hero).ok()?;
        let doc = gltf::Gltf::from_slice(&bytes).ok()?;
        let k = doc.animations().position(|a| a.name() == Some(name))?;
        bvh2gltf_runtime::Rig::from_slice_clip(&bytes, &hero, k)
            .ok()
            .map(|r| r.duration())
    };
    assert!(near(length("wave"), 90), "{}", w.log());
    // wave (90 frames) becomes jump's motion (60 frames)
    p.sample("jump", "in/hero/wave.bvh");
    w.follows("a changed clip rebuilds the bundle", || {
        near(length("wave"), 60)
    });
    assert!(near(length("walk"), 90));
    // a new clip
    p.sample("jump", "in/hero/jump.bvh");
    w.follows("a new clip joins the bundle", || near(length("jump"), 60));
    // (the line follows the file: the watcher writes the output, then logs it)
    w.follows("the log names the added clip", || {
        w.log()
            .contains("built [[bundle]] hero.glb -> out/hero.glb (input in/hero/jump.bvh added)")
    });
    assert_eq!(p.outputs("glb"), ["hero.glb"], "{}", w.log());
    assert!(!w.log().contains("FAILED"), "{}", w.log());
    // a clip of another skeleton: the bundle fails once, keeps its file, and is not tried again
    // for other files' events
    let walk = String::from_utf8(sample("walk")).unwrap();
    let longer = walk.replacen(
        "OFFSET 0.0000 -42.0000 0.0000",
        "OFFSET 0.0000 -45.0000 0.0000",
        1,
    );
    assert_ne!(walk, longer);
    p.write("in/hero/zz_other.bvh", longer.as_bytes());
    w.follows("the mismatch is reported", || {
        w.log()
            .contains("FAILED [[bundle]] hero.glb: pipeline.toml:")
    });
    p.sample("wave", "in/solo.bvh");
    w.follows("another input is converted", || {
        loads(&p.path("out/solo.glb"))
    });
    assert_eq!(
        w.log().matches("FAILED [[bundle]] hero.glb").count(),
        1,
        "{}",
        w.log()
    );
    assert!(near(length("jump"), 60), "the bundle keeps its file");
    // the odd clip removed (the file is then up to date with its clips), a clip changed: built
    std::fs::remove_file(p.path("in/hero/zz_other.bvh")).unwrap();
    p.sample("wave", "in/hero/wave.bvh");
    w.follows("the bundle is built again", || near(length("wave"), 90));
    assert!(near(length("jump"), 60) && near(length("walk"), 90));
}
