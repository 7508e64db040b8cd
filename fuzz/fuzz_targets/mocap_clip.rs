//! Fuzz target: the DeepMimic clip reader (`mocap::parse_clip`), then the clip's step and its
//! joint-space conversion, must return `Ok` or a typed error.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let options = mocap::ParseOptions::default();
    if let Ok(clip) = mocap::parse_clip(data, "fuzz.txt", &options) {
        let _ = clip.dt(mocap::DEFAULT_DT_REL_TOLERANCE);
        let _ = mocap::to_joint_space(&clip, &mocap::ConvertOptions::with_root());
    }
});
