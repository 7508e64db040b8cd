//! The 20 clip names (file paths relative to the motions folder, without `.txt`).

/// The 20 clips, byte-wise sorted: the 15 DeepMimic humanoid clips `humanoid3d_*` and the 5
/// `walker/*` walking cycles, all on the same 13-body humanoid (see [`crate::skeleton`]).
/// The wheel's motions folder also holds `laikago_walk.txt` (a quadruped, 20 numbers per
/// frame); it is not part of this dataset.
pub const CLIP_NAMES: [&str; 20] = [
    "humanoid3d_backflip",
    "humanoid3d_cartwheel",
    "humanoid3d_crawl",
    "humanoid3d_dance_a",
    "humanoid3d_dance_b",
    "humanoid3d_getup_facedown",
    "humanoid3d_getup_faceup",
    "humanoid3d_jump",
    "humanoid3d_kick",
    "humanoid3d_punch",
    "humanoid3d_roll",
    "humanoid3d_run",
    "humanoid3d_spin",
    "humanoid3d_spinkick",
    "humanoid3d_walk",
    "walker/0walk_forward",
    "walker/turn_left0",
    "walker/turn_left1",
    "walker/turn_right0",
    "walker/turn_right1",
];

/// The walking cycles: `humanoid3d_walk` and the five `walker/*` clips.
pub const WALKING_CLIPS: [&str; 6] = [
    "humanoid3d_walk",
    "walker/0walk_forward",
    "walker/turn_left0",
    "walker/turn_left1",
    "walker/turn_right0",
    "walker/turn_right1",
];

/// True if `name` is one of [`CLIP_NAMES`].
pub fn is_clip_name(name: &str) -> bool {
    CLIP_NAMES.contains(&name)
}

/// The file of clip `name`, relative to the cache directory (and to the motions folder of the
/// wheel): `name` + `.txt`, e.g. `walker/0walk_forward.txt`.
pub fn clip_file(name: &str) -> String {
    format!("{name}.txt")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_sorted_unique_and_walking_clips_are_names() {
        let mut sorted = CLIP_NAMES.to_vec();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted, CLIP_NAMES.to_vec());
        assert!(WALKING_CLIPS.iter().all(|n| is_clip_name(n)));
        assert!(!is_clip_name("laikago_walk"));
        assert_eq!(clip_file("walker/turn_left0"), "walker/turn_left0.txt");
    }
}
