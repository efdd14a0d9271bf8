//! Any bytes: the BVH parser returns a model or a located error, never panics or hangs; a model
//! written back parses to the same model.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(bvh) = bvh2gltf_bvh::parse(data, &Default::default()) {
        if bvh.motion.to_vec().iter().all(|v| v.is_finite()) && bvh.frame_time.is_finite() {
            let text = bvh2gltf_bvh::write::to_text(&bvh);
            let back = bvh2gltf_bvh::parse(text.as_bytes(), &Default::default())
                .expect("written BVH parses");
            assert_eq!(back.joints.len(), bvh.joints.len());
            assert_eq!(back.motion, bvh.motion);
        }
    }
});
