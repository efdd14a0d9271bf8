//! Any bytes: the runtime's glTF reader (plain and meshopt-compressed) gives a rig or an error,
//! never a panic; a rig samples and runs the IK pass.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(rig) = bvh2gltf_runtime::Rig::from_slice(data, std::path::Path::new("fuzz.glb")) {
        let (mut pose, mut world) = (Vec::new(), Vec::new());
        for t in [0.0, 0.25, 1.0] {
            rig.world_positions_ik(t, &mut pose, &mut world);
        }
    }
});
