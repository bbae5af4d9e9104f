//! Deterministic seeding: every random stream is keyed by *what* it is for (seed, frame, sensor, item), never
//! by which thread draws it, so the same seed gives byte-identical data for any thread count.

/// SplitMix64's finaliser: a bijective 64-bit mix.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seed derived from a path of keys, e.g. `derive(&[seed, frame, sensor_index])`.
pub fn derive(keys: &[u64]) -> u64 {
    keys.iter()
        .fold(0x5EED_CA1Bu64, |acc, &k| mix64(acc ^ mix64(k)))
}

/// The seed of global frame `frame` of a dataset generated with `seed` (recorded in its `labels.json`); every
/// per-frame stream derives from it, so a frame's content does not depend on which shard or run made it.
pub fn frame_seed(seed: u64, frame: usize) -> u64 {
    derive(&[seed, frame as u64])
}

/// Stream tags for [`derive`], so two uses of the same indices never share a stream.
pub mod stream {
    pub const LIDAR: u64 = 1;
    pub const CAMERA: u64 = 2;
    pub const CAPTURE_LOG: u64 = 3;
    pub const CAMERA_FIXED_PATTERN: u64 = 4;
    pub const OPERATOR: u64 = 5;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derive_depends_on_every_key_and_their_order() {
        let a = derive(&[1, 2, 3]);
        assert_ne!(a, derive(&[1, 2, 4]));
        assert_ne!(a, derive(&[3, 2, 1]));
        assert_ne!(a, derive(&[1, 2]));
        assert_eq!(a, derive(&[1, 2, 3]));
    }
}
