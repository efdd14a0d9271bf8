//! The runtime's glTF reader never panics on damaged files: it returns an error or a rig.
//!
//! `Rig::from_slice` turns any panic of the reader into an error, so a `catch_unwind` around it
//! could never see one: the mutation tests run the reader without that guard
//! (`Rig::from_slice_unguarded`) under `catch_unwind` and count its panics (this needs
//! `panic = "unwind"`, which test builds use), and check that `from_slice` gives the same result.

use std::path::Path;

use bvh2gltf_convert::convert::convert_file;
use bvh2gltf_convert::Settings;
use bvh2gltf_runtime::Rig;

use crate::util::rng::Rng;

fn sample_glb(dir: &Path, ik: bool) -> Vec<u8> {
    let out = dir.join("walk.glb");
    let s = Settings::default().with_ik_targets(ik);
    convert_file(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/walk.bvh"),
        &out,
        &s,
    )
    .unwrap();
    std::fs::read(out).unwrap()
}

#[test]
fn damaged_glb_files_give_errors_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    let good = sample_glb(dir.path(), true);
    let json_len = u32::from_le_bytes(good[12..16].try_into().unwrap()) as usize;
    let mut rng = Rng::new(0x9e37_79b9_7f4a_7c15);
    let (mut ok, mut err, mut panics) = (0, 0, Vec::new());
    for i in 0..3000 {
        let mut bytes = good.clone();
        // JSON text (where the structure is) in most cases, the binary chunk in the rest
        let region = if i % 4 == 3 {
            20 + json_len..bytes.len()
        } else {
            20..20 + json_len
        };
        for _ in 0..1 + rng.below(3) {
            let at = region.start + rng.below(region.end - region.start);
            bytes[at] = match rng.below(4) {
                0 => b'9',
                1 => b'-',
                2 => rng.byte(),
                _ => b' ',
            };
        }
        let path = Path::new("damaged.glb");
        let unguarded = std::panic::catch_unwind(|| Rig::from_slice_unguarded(&bytes, path));
        // The guarded reader, outside any catch_unwind: a panic here fails the test.
        let guarded = Rig::from_slice(&bytes, path);
        match unguarded {
            Ok(Ok(rig)) => {
                ok += 1;
                // (compared as text: a mutated number can be NaN, which is not equal to itself)
                assert_eq!(
                    format!("{:?}", guarded.as_ref().ok()),
                    format!("{:?}", Some(&rig)),
                    "mutation {i}"
                );
                // a rig that loads must also sample without panicking
                let (mut pose, mut world) = (Vec::new(), Vec::new());
                for t in [0.0, 0.37, 1.0, 99.0] {
                    rig.local_pose_ik(t, &mut pose);
                    rig.world_positions(t, &mut pose, &mut world);
                }
            }
            Ok(Err(e)) => {
                err += 1;
                assert_eq!(
                    guarded.map_err(|g| g.to_string()).err(),
                    Some(e.to_string()),
                    "mutation {i}"
                );
            }
            Err(_) => {
                panics.push(i);
                assert!(guarded.is_err(), "mutation {i}: from_slice after a panic");
            }
        }
    }
    assert!(
        panics.is_empty(),
        "the reader panicked on {} of 3000 mutations: {panics:?}",
        panics.len()
    );
    assert!(
        err > 100 && ok > 100,
        "ok {ok}, err {err}: mutations should hit both outcomes"
    );
}

#[test]
fn truncated_glb_files_give_errors() {
    let dir = tempfile::tempdir().unwrap();
    let good = sample_glb(dir.path(), false);
    for cut in (0..good.len()).step_by(97) {
        let path = Path::new("cut.glb");
        let r = std::panic::catch_unwind(|| Rig::from_slice_unguarded(&good[..cut], path));
        assert!(matches!(r, Ok(Err(_))), "cut at {cut} of {}", good.len());
        assert!(Rig::from_slice(&good[..cut], path).is_err(), "cut at {cut}");
    }
}
