//! `--preview-mesh`: off by default; on, a skinned stick figure bound to the skin whose bones end
//! at the joints' bind positions, that validates cleanly (Khronos validator, no unused skin) and
//! that three.js skins as the BVH forward kinematics predicts (tests/node/preview_mesh.mjs).

use std::path::{Path, PathBuf};
use std::process::Command;

use glam::{Mat4, Vec3};

use crate::util;

fn sample(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("samples")
        .join(name)
}

/// The mesh of a file: bind positions of the skin joints (from the inverse bind matrices),
/// vertex positions, and the skin joint of each vertex (asserting weight 1 on it).
struct Figure {
    joint_names: Vec<String>,
    bind: Vec<Vec3>,
    positions: Vec<Vec3>,
    vertex_joint: Vec<usize>,
    triangles: usize,
}

fn figure(path: &Path) -> Figure {
    let (doc, buffers) = util::import(path);
    let nodes: Vec<gltf::Node> = doc.nodes().filter(|n| n.mesh().is_some()).collect();
    assert_eq!(nodes.len(), 1, "one mesh node");
    let node = &nodes[0];
    let skin = node.skin().expect("the mesh node is skinned");
    assert_eq!(skin.index(), 0);
    assert!(
        doc.scenes()
            .next()
            .unwrap()
            .nodes()
            .any(|n| n.index() == node.index()),
        "at the scene root"
    );
    let read = |b: gltf::Buffer| Some(&buffers[b.index()][..]);
    let joint_names = skin
        .joints()
        .map(|j| j.name().unwrap_or("").to_string())
        .collect();
    let bind = skin
        .reader(read)
        .read_inverse_bind_matrices()
        .unwrap()
        .map(|m| {
            Mat4::from_cols_array_2d(&m)
                .inverse()
                .transform_point3(Vec3::ZERO)
        })
        .collect();
    let mesh = node.mesh().unwrap();
    let prim = mesh.primitives().next().unwrap();
    let r = prim.reader(read);
    let positions: Vec<Vec3> = r.read_positions().unwrap().map(Vec3::from).collect();
    let joints: Vec<[u16; 4]> = r.read_joints(0).unwrap().into_u16().collect();
    let weights: Vec<[f32; 4]> = r.read_weights(0).unwrap().into_f32().collect();
    assert_eq!(
        (joints.len(), weights.len()),
        (positions.len(), positions.len())
    );
    for w in &weights {
        assert_eq!(w, &[1.0, 0.0, 0.0, 0.0]);
    }
    let triangles = r.read_indices().unwrap().into_u32().count() / 3;
    Figure {
        joint_names,
        bind,
        positions,
        vertex_joint: joints.iter().map(|j| j[0] as usize).collect(),
        triangles,
    }
}

#[test]
fn off_by_default_and_on_a_stick_figure_ending_at_the_joints() {
    let dir = tempfile::tempdir().unwrap();
    let plain = dir.path().join("plain.glb");
    let with = dir.path().join("with.glb");
    let a = util::convert_report(&sample("walk.bvh"), &plain, &[]);
    let b = util::convert_report(&sample("walk.bvh"), &with, &["--preview-mesh"]);
    let (doc, _) = util::import(&plain);
    assert_eq!(doc.meshes().count(), 0, "no mesh unless asked");
    // the animation and its error are the same with the mesh
    assert_eq!(a["error"], b["error"]);
    assert_eq!(a["kept_frames"], b["kept_frames"]);
    assert!(b["bytes"].as_u64() > a["bytes"].as_u64());
    let f = figure(&with);
    let bvh = bvh2gltf_convert::convert::read_bvh(&sample("walk.bvh"), false).unwrap();
    // one octahedron (6 vertices, 8 triangles) per joint with a parent and a non-zero OFFSET
    let bones = bvh
        .joints
        .iter()
        .filter(|j| j.parent.is_some() && j.offset.iter().any(|&c| c != 0.0))
        .count();
    assert_eq!(f.positions.len(), 6 * bones);
    assert_eq!(f.triangles, 8 * bones);
    // each bone runs from its joint's bind position to a child's, and is weighted to the joint
    let height = b["height"].as_f64().unwrap() * b["scale"].as_f64().unwrap();
    for (k, chunk) in f.positions.chunks(6).enumerate() {
        let s = f.vertex_joint[6 * k];
        assert!(f.vertex_joint[6 * k..6 * k + 6].iter().all(|&j| j == s));
        assert!(
            (chunk[0] - f.bind[s]).length() < 1e-6,
            "bone {k} starts at joint {s}"
        );
        let child = f
            .bind
            .iter()
            .position(|p| (*p - chunk[1]).length() < 1e-6)
            .expect("the tip is at a joint");
        let parent = bvh
            .joints
            .iter()
            .find(|j| j.name == f.joint_names[child])
            .unwrap()
            .parent;
        assert_eq!(
            parent.map(|p| bvh.joints[p].name.as_str()),
            Some(f.joint_names[s].as_str())
        );
        // thin: the widest point is within 2 % of the height from the axis
        let axis = (chunk[1] - chunk[0]).normalize();
        for p in &chunk[2..] {
            let off = *p - chunk[0];
            let r = (off - axis * off.dot(axis)).length() as f64;
            assert!(r > 0.0 && r <= 0.02 * height + 1e-6, "radius {r}");
        }
    }
}

#[test]
fn gltf_meshopt_and_bounded_outputs_carry_the_mesh_too() {
    let dir = tempfile::tempdir().unwrap();
    let g = dir.path().join("walk.gltf");
    util::convert_report(
        &sample("jump.bvh"),
        &g,
        &["--preview-mesh", "--keys", "bounded"],
    );
    let f = figure(&g);
    assert!(!f.positions.is_empty());
    let m = dir.path().join("m.glb");
    let r = util::convert_report(
        &sample("jump.bvh"),
        &m,
        &[
            "--preview-mesh",
            "--keys",
            "bounded",
            "--compress",
            "meshopt",
        ],
    );
    assert!(r["error"]["sampler"]["max_pct"].as_f64().unwrap() <= 0.1);
    let bytes = std::fs::read(&m).unwrap();
    let glb = gltf::binary::Glb::from_slice(&bytes).unwrap();
    let json: serde_json::Value = serde_json::from_slice(&glb.json).unwrap();
    assert_eq!(json["meshes"].as_array().map(Vec::len), Some(1));
    assert_eq!(json["nodes"].as_array().unwrap().last().unwrap()["skin"], 0);
}

#[test]
fn pipeline_preview_mesh_key_builds_with_the_mesh_and_rebuilds_when_it_changes() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    std::fs::create_dir(root.join("in")).unwrap();
    std::fs::copy(sample("wave.bvh"), root.join("in/wave.bvh")).unwrap();
    let toml = |on: bool| {
        std::fs::write(
            root.join("pipeline.toml"),
            format!("[input]\nroots = [\"in\"]\n[output]\nroot = \"out\"\n[convert]\npreview_mesh = {on}\n"),
        )
        .unwrap();
    };
    let build = || {
        let out = util::bin()
            .current_dir(root)
            .args(["build", "--quiet"])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let (doc, _) = util::import(&root.join("out/wave.glb"));
        doc.meshes().count()
    };
    toml(true);
    assert_eq!(build(), 1);
    toml(false);
    assert_eq!(build(), 0, "the setting is part of the effective settings");
    let out = util::bin().current_dir(root).arg("check").output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    toml(true);
    build();
    let out = util::bin().current_dir(root).arg("check").output().unwrap();
    assert!(
        out.status.success(),
        "check passes a file with the mesh: {}",
        String::from_utf8_lossy(&out.stdout)
    );
}

/// The validator's final line for a file.
fn validate(file: &Path) -> String {
    let out = Command::new(util::shared("tools").join("validate"))
        .arg(file)
        .output()
        .unwrap_or_else(|e| panic!("cannot run the validator (Node.js?): {e}"));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
#[ignore = "needs ../shared"]
fn every_corpus_file_with_the_mesh_validates_clean_without_the_unused_skin_note() {
    let dir = tempfile::tempdir().unwrap();
    let mut failures = Vec::new();
    let files = util::corpus();
    for (k, f) in files.iter().enumerate() {
        // every file in the default mode; every 8th also as bounded meshopt and as .gltf
        let mut runs = vec![("glb", vec!["--preview-mesh"])];
        if k % 8 == 0 {
            runs.push((
                "glb",
                vec![
                    "--preview-mesh",
                    "--keys",
                    "bounded",
                    "--compress",
                    "meshopt",
                ],
            ));
            runs.push(("gltf", vec!["--preview-mesh", "--ik-targets"]));
        }
        for (n, (ext, flags)) in runs.into_iter().enumerate() {
            let out = dir.path().join(format!("{k}_{n}.{ext}"));
            util::convert_report(f, &out, &flags);
            let v = validate(&out);
            let last = v.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("");
            if !last.starts_with("errors=0 warnings=0 ") || v.contains("UNUSED_OBJECT") {
                failures.push(format!("{} {flags:?}: {v}", util::short(f)));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The folder holding the npm packages ../shared/tools installs (as its `_run` finds it).
fn tools_node_modules() -> PathBuf {
    let cache = std::env::var_os("BVH_TOOLS_CACHE")
        .map(PathBuf::from)
        .or_else(|| {
            std::env::var_os("XDG_CACHE_HOME").map(|x| PathBuf::from(x).join("bvh-gltf-tools"))
        })
        .or_else(|| {
            std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/bvh-gltf-tools"))
        })
        .unwrap_or_else(|| PathBuf::from("/tmp/.cache/bvh-gltf-tools"));
    cache.join("node_modules")
}

#[test]
#[ignore = "needs ../shared"]
fn three_js_skins_the_preview_mesh_as_the_bvh_forward_kinematics_predicts() {
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join("walk.glb");
    let input = sample("walk.bvh");
    let r = util::convert_report(&input, &glb, &["--preview-mesh", "--keys", "all"]);
    // the validator run also installs three.js into the tools cache
    let v = validate(&glb);
    assert!(v.contains("errors=0 warnings=0 infos=0"), "{v}");
    let modules = tools_node_modules();
    assert!(
        modules.join("three").is_dir(),
        "{} has no three",
        modules.display()
    );

    let f = figure(&glb);
    let bvh = bvh2gltf_convert::convert::read_bvh(&input, false).unwrap();
    let scale = r["scale"].as_f64().unwrap();
    let fk = bvh2gltf_bvh::fk::world_positions(&bvh);
    let (f0, f1) = (10usize, 60usize);
    let times: Vec<f32> = [f0, f1]
        .iter()
        .map(|&i| (i as f64 * bvh.frame_time) as f32)
        .collect();
    let joint = |name: &str| bvh.joints.iter().position(|j| j.name == name).unwrap();
    // the vertices at joints: a bone's tail (weighted to its own joint) always sits on that
    // joint; its tip (weighted to the parent) sits on the child joint when the child's OFFSET is
    // rigid (no position channels)
    let mut vertices = Vec::new();
    for (i, p) in f.positions.iter().enumerate() {
        let Some(s) = f.bind.iter().position(|b| (*b - *p).length() < 1e-6) else {
            continue;
        };
        let j = joint(&f.joint_names[s]);
        if f.vertex_joint[i] != s && bvh.joints[j].has_position() {
            continue;
        }
        let at: Vec<[f64; 3]> = [f0, f1]
            .iter()
            .map(|&fr| (fk[fr][j] * scale).to_array())
            .collect();
        vertices.push(serde_json::json!({ "index": i, "at": at }));
    }
    assert!(
        vertices.len() >= f.positions.len() / 3,
        "{} vertices at joints",
        vertices.len()
    );
    let expected = serde_json::json!({
        "joints": f.joint_names,
        "times": times,
        "vertices": vertices,
        "tolerance": 1e-4,
    });
    let exp = dir.path().join("expected.json");
    std::fs::write(&exp, serde_json::to_vec(&expected).unwrap()).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/node/preview_mesh.mjs");
    let out = Command::new("node")
        .arg(&script)
        .arg(&glb)
        .arg(&exp)
        .arg(&modules)
        .output()
        .unwrap_or_else(|e| panic!("cannot run node: {e}"));
    let text = String::from_utf8_lossy(&out.stdout);
    eprintln!("three.js: {}", text.trim());
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let moved: f64 = text
        .split_whitespace()
        .find_map(|kv| kv.strip_prefix("max_move="))
        .and_then(|v| v.parse().ok())
        .unwrap();
    let height = r["height"].as_f64().unwrap() * scale;
    assert!(
        moved > 0.05 * height,
        "the figure moves between the two times: {text}"
    );
    assert!(
        text.contains(&format!("bones={}", bvh.joints.len())),
        "{text}"
    );
}
