//! Any bytes: parse + convert (the first byte picks the key mode, IK targets and the bounded
//! keys' effort) gives a model or an error, never a panic; a model that converts encodes and
//! reads back.
#![no_main]
use libfuzzer_sys::fuzz_target;

use bvh2gltf_convert::keys::KeyMode;
use bvh2gltf_convert::settings::Effort;
use bvh2gltf_convert::Settings;

fuzz_target!(|data: &[u8]| {
    let Some((&mode, text)) = data.split_first() else {
        return;
    };
    let Ok(bvh) = bvh2gltf_bvh::parse(text, &Default::default()) else {
        return;
    };
    // keep each run short: the fuzzer looks for crashes, not for slow large clips
    if bvh.joints.len() > 64 || bvh.frames > 64 {
        return;
    }
    let keys = match mode % 3 {
        0 => KeyMode::All,
        1 => KeyMode::Features,
        _ => KeyMode::Bounded,
    };
    let effort = match (mode >> 5) % 3 {
        0 => Effort::Best,
        1 => Effort::Balanced,
        _ => Effort::Fast,
    };
    let mut settings = Settings::default().with_keys(keys).with_effort(effort);
    settings.ik_targets = mode & 0x10 != 0;
    if let Ok(prepared) = bvh2gltf_convert::convert::convert_bvh(&bvh, "fuzz", &settings) {
        if let Ok(enc) = bvh2gltf_convert::write::encode(&prepared.model, None) {
            let glb = bvh2gltf_convert::write::glb_bytes(&enc).expect("GLB of an encoded model");
            bvh2gltf_runtime::Rig::from_slice(&glb, std::path::Path::new("fuzz.glb"))
                .expect("our own GLB reads back");
        }
    }
});
