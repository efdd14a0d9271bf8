//! The runtime's glTF reader never panics on damaged files: it returns an error or a rig.

use std::path::Path;

use bvh2gltf_convert::convert::{convert_file, Settings};
use bvh2gltf_runtime::Rig;

use crate::util::rng::Rng;

fn sample_glb(dir: &Path, ik: bool) -> Vec<u8> {
    let out = dir.join("walk.glb");
    let s = Settings {
        ik_targets: ik,
        ..Settings::default()
    };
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
    let (mut ok, mut err) = (0, 0);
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
        let rig = std::panic::catch_unwind(|| Rig::from_slice(&bytes, Path::new("damaged.glb")));
        match rig {
            Ok(Ok(rig)) => {
                ok += 1;
                // a rig that loads must also sample without panicking
                let (mut pose, mut world) = (Vec::new(), Vec::new());
                for t in [0.0, 0.37, 1.0, 99.0] {
                    rig.local_pose_ik(t, &mut pose);
                    rig.world_positions(t, &mut pose, &mut world);
                }
            }
            Ok(Err(_)) => err += 1,
            Err(_) => panic!("Rig::from_slice panicked on mutation {i}"),
        }
    }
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
        let r = std::panic::catch_unwind(|| Rig::from_slice(&good[..cut], Path::new("cut.glb")));
        assert!(matches!(r, Ok(Err(_))), "cut at {cut} of {}", good.len());
    }
}
