//! Deterministic randomness for the renderer: seed mixing, per-purpose
//! generators and lattice value noise.
//!
//! Every random choice is derived from explicit parts (seed, scenario, phase,
//! frame index, purpose), never from thread order, so frames rendered in
//! parallel are identical to frames rendered one by one.

use super::texture::fast_floor;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// SplitMix64's finaliser: a fast, well-mixed 64-bit hash.
pub fn hash64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// One seed from an ordered list of parts.
pub fn mix(parts: &[u64]) -> u64 {
    parts
        .iter()
        .fold(0x5eed_c11c_ba17_u64, |acc, &p| hash64(acc ^ hash64(p)))
}

/// A generator for one purpose, seeded from `parts`.
pub fn rng(parts: &[u64]) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(mix(parts))
}

/// A 32-bit seed for the lattice noise functions below.
pub fn noise_seed(parts: &[u64]) -> u32 {
    mix(parts) as u32
}

/// Hash of a lattice point, uniform in `[0, 1)`.
#[inline]
pub fn lattice(seed: u32, x: i32, y: i32) -> f32 {
    let mut h = seed ^ (x as u32).wrapping_mul(0x27d4_eb2d);
    h = (h ^ (h >> 15)).wrapping_mul(0x85eb_ca6b);
    h ^= (y as u32).wrapping_mul(0x1656_67b1);
    h = (h ^ (h >> 13)).wrapping_mul(0xc2b2_ae35);
    h ^= h >> 16;
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// Smooth value noise in `[0, 1]` with one lattice cell per unit.
#[inline]
pub fn value(seed: u32, x: f32, y: f32) -> f32 {
    let (ix, iy) = (fast_floor(x), fast_floor(y));
    let (tx, ty) = (x - ix as f32, y - iy as f32);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let a = lattice(seed, ix, iy);
    let b = lattice(seed, ix + 1, iy);
    let c = lattice(seed, ix, iy + 1);
    let d = lattice(seed, ix + 1, iy + 1);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

/// Fractal value noise in about `[0, 1]`: `octaves` layers, each twice the
/// frequency and half the amplitude of the previous one.
#[inline]
pub fn fbm(seed: u32, x: f32, y: f32, octaves: u32) -> f32 {
    let (mut sum, mut amp, mut norm, mut f) = (0.0, 1.0, 0.0, 1.0);
    for o in 0..octaves {
        sum += amp * value(seed.wrapping_add(o.wrapping_mul(0x9e37_79b9)), x * f, y * f);
        norm += amp;
        amp *= 0.5;
        f *= 2.03;
    }
    sum / norm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_deterministic_and_bounded() {
        for i in 0..200 {
            let (x, y) = (i as f32 * 0.37 - 20.0, i as f32 * -0.91 + 5.0);
            let v = fbm(7, x, y, 4);
            assert_eq!(v, fbm(7, x, y, 4));
            assert!((0.0..=1.0).contains(&v));
        }
        assert_ne!(mix(&[1, 2]), mix(&[2, 1]));
    }
}
