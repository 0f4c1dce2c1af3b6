//! Keyed BLAKE2s-256 (RFC 7693), compact: the link's MAC.
//!
//! The same function as the `blake2` crate's `Blake2sMac256` (a 32-byte key, a
//! 32-byte digest, no salt or personalisation), tested against it. Written here, with
//! its ten rounds in a loop rather than unrolled, because the crate's unrolled
//! compression function alone was 4.3 KB of a firmware's flash; this one is a fraction
//! of that, for about a third more instructions a block (a frame's MAC takes one or
//! two blocks).

// Every index below is a constant, a const parameter, or masked below 16 (SIGMA's
// entries): the compiler removes the bounds checks, and no panic path is linked in.
#![allow(clippy::indexing_slicing)]

/// The initialisation vector (SHA-256's).
const IV: [u32; 8] =
    [0x6A09_E667, 0xBB67_AE85, 0x3C6E_F372, 0xA54F_F53A, 0x510E_527F, 0x9B05_688C, 0x1F83_D9AB, 0x5BE0_CD19];

/// The message schedule of each round.
const SIGMA: [[u8; 16]; 10] = [
    [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15],
    [14, 10, 4, 8, 9, 15, 13, 6, 1, 12, 0, 2, 11, 7, 5, 3],
    [11, 8, 12, 0, 5, 2, 15, 13, 10, 14, 3, 6, 7, 1, 9, 4],
    [7, 9, 3, 1, 13, 12, 11, 14, 2, 6, 5, 10, 4, 0, 15, 8],
    [9, 0, 5, 7, 2, 4, 10, 15, 14, 1, 11, 12, 6, 8, 3, 13],
    [2, 12, 6, 10, 0, 11, 8, 3, 4, 13, 7, 5, 15, 14, 1, 9],
    [12, 5, 1, 15, 14, 13, 4, 10, 0, 7, 6, 3, 9, 2, 8, 11],
    [13, 11, 7, 14, 12, 1, 3, 9, 5, 0, 15, 4, 8, 6, 2, 10],
    [6, 15, 14, 9, 11, 3, 0, 8, 12, 2, 13, 7, 1, 4, 10, 5],
    [10, 2, 8, 4, 7, 6, 1, 5, 15, 11, 9, 14, 3, 12, 13, 0],
];

/// Bytes of a block.
const BLOCK: usize = 64;

/// Bytes of a key and of the digest.
pub const LEN: usize = 32;

/// A keyed BLAKE2s-256 in progress.
#[derive(Clone)]
pub struct Blake2sMac {
    h: [u32; 8],
    /// Bytes compressed so far.
    t: u64,
    /// The block being filled: it is compressed only once more input comes, since
    /// the last block (full or not) is compressed with the final flag.
    buf: [u8; BLOCK],
    len: usize,
}

impl core::fmt::Debug for Blake2sMac {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("Blake2sMac(..)")
    }
}

impl Blake2sMac {
    /// Keyed with `key`, for a 32-byte digest: the key, padded with zeros, is the first
    /// block.
    #[must_use]
    pub fn new(key: &[u8; LEN]) -> Self {
        let mut h = IV;
        // The parameter block: digest length 32, key length 32, fanout 1, depth 1.
        h[0] ^= 0x0101_0000 ^ ((LEN as u32) << 8) ^ LEN as u32;
        let mut buf = [0u8; BLOCK];
        for (b, k) in buf.iter_mut().zip(key) {
            *b = *k;
        }
        Self { h, t: 0, buf, len: BLOCK }
    }

    /// Adds `data`.
    pub fn update(&mut self, mut data: &[u8]) {
        while !data.is_empty() {
            if self.len == BLOCK {
                self.t += BLOCK as u64;
                compress(&mut self.h, &self.buf, self.t, false);
                self.len = 0;
            }
            let take = (BLOCK - self.len).min(data.len());
            let Some((now, rest)) = data.split_at_checked(take) else { return };
            for (b, d) in self.buf.iter_mut().skip(self.len).zip(now) {
                *b = *d;
            }
            self.len += take;
            data = rest;
        }
    }

    /// The digest.
    #[must_use]
    pub fn finalize(mut self) -> [u8; LEN] {
        self.t += self.len as u64;
        for b in self.buf.iter_mut().skip(self.len) {
            *b = 0;
        }
        compress(&mut self.h, &self.buf, self.t, true);
        let mut out = [0u8; LEN];
        for (o, h) in out.chunks_exact_mut(4).zip(self.h) {
            o.copy_from_slice(&h.to_le_bytes());
        }
        out
    }
}

/// The mixing function on words `A`, `B`, `C`, `D` of `v` (constants: no bounds check).
#[inline(always)]
fn g<const A: usize, const B: usize, const C: usize, const D: usize>(v: &mut [u32; 16], x: u32, y: u32) {
    v[A] = v[A].wrapping_add(v[B]).wrapping_add(x);
    v[D] = (v[D] ^ v[A]).rotate_right(16);
    v[C] = v[C].wrapping_add(v[D]);
    v[B] = (v[B] ^ v[C]).rotate_right(12);
    v[A] = v[A].wrapping_add(v[B]).wrapping_add(y);
    v[D] = (v[D] ^ v[A]).rotate_right(8);
    v[C] = v[C].wrapping_add(v[D]);
    v[B] = (v[B] ^ v[C]).rotate_right(7);
}

/// The compression function `F`.
fn compress(h: &mut [u32; 8], block: &[u8; BLOCK], t: u64, last: bool) {
    let mut m = [0u32; 16];
    // `as_chunks`, not `chunks_exact` and `copy_from_slice`: each word's 4 bytes are an
    // array, so there is no length check (whose panic message brought `core::fmt`'s
    // integer formatting into a firmware).
    for (w, b) in m.iter_mut().zip(block.as_chunks::<4>().0) {
        *w = u32::from_le_bytes(*b);
    }
    let mut v = [0u32; 16];
    v[..8].copy_from_slice(h);
    v[8..].copy_from_slice(&IV);
    v[12] ^= t as u32;
    v[13] ^= (t >> 32) as u32;
    if last {
        v[14] = !v[14];
    }
    // `& 15`: every entry of SIGMA is below 16, which the compiler cannot see in a loop.
    let w = |s: &[u8; 16], i: usize| m[usize::from(s[i]) & 15];
    for s in &SIGMA {
        g::<0, 4, 8, 12>(&mut v, w(s, 0), w(s, 1));
        g::<1, 5, 9, 13>(&mut v, w(s, 2), w(s, 3));
        g::<2, 6, 10, 14>(&mut v, w(s, 4), w(s, 5));
        g::<3, 7, 11, 15>(&mut v, w(s, 6), w(s, 7));
        g::<0, 5, 10, 15>(&mut v, w(s, 8), w(s, 9));
        g::<1, 6, 11, 12>(&mut v, w(s, 10), w(s, 11));
        g::<2, 7, 8, 13>(&mut v, w(s, 12), w(s, 13));
        g::<3, 4, 9, 14>(&mut v, w(s, 14), w(s, 15));
    }
    for (i, h) in h.iter_mut().enumerate() {
        *h ^= v[i & 15] ^ v[(i + 8) & 15];
    }
}

#[cfg(test)]
mod tests {
    use blake2::Blake2sMac256;
    use blake2::digest::{KeyInit, Mac};

    use super::*;

    fn theirs(key: &[u8; 32], parts: &[&[u8]]) -> [u8; 32] {
        let mut mac = <Blake2sMac256 as KeyInit>::new(key.into());
        for p in parts {
            mac.update(p);
        }
        mac.finalize().into_bytes().into()
    }

    fn ours(key: &[u8; 32], parts: &[&[u8]]) -> [u8; 32] {
        let mut mac = Blake2sMac::new(key);
        for p in parts {
            mac.update(p);
        }
        mac.finalize()
    }

    /// RFC 7693's keyed test: key 00..1f, message 00..ff of every length (the
    /// reference `blake2s-kat` vectors are this family); checked against the crate.
    #[test]
    fn every_length_up_to_four_blocks_and_any_split() {
        let key: [u8; 32] = core::array::from_fn(|i| i as u8);
        let msg: Vec<u8> = (0..=255u8).collect();
        for len in 0..=256 {
            let m = &msg[..len];
            assert_eq!(ours(&key, &[m]), theirs(&key, &[m]), "length {len}");
            for cut in [0, 1, 63, 64, 65, len / 2, len] {
                let cut = cut.min(len);
                assert_eq!(ours(&key, &[&m[..cut], &m[cut..]]), theirs(&key, &[m]), "length {len} cut {cut}");
            }
        }
    }

    /// The first vectors of the reference implementation's keyed known answers
    /// (`blake2s-kat.txt`, key 00..1f): the empty message and `00`.
    #[test]
    fn known_answers() {
        let key: [u8; 32] = core::array::from_fn(|i| i as u8);
        let hex = |s: &str| -> Vec<u8> {
            (0..s.len()).step_by(2).map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap()).collect()
        };
        assert_eq!(ours(&key, &[]).to_vec(), hex("48a8997da407876b3d79c0d92325ad3b89cbb754d86ab71aee047ad345fd2c49"));
        assert_eq!(
            ours(&key, &[&[0]]).to_vec(),
            hex("40d15fee7c328830166ac3f918650f807e7e01e177258cdc0a39b11f598066f1")
        );
    }

    #[test]
    fn random_keys_and_messages() {
        let mut s = 0x0123_4567_89AB_CDEFu64;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        for _ in 0..2_000 {
            let key: [u8; 32] = core::array::from_fn(|_| next() as u8);
            let len = (next() % 200) as usize;
            let m: Vec<u8> = (0..len).map(|_| next() as u8).collect();
            let cut = (next() as usize) % (len + 1);
            assert_eq!(ours(&key, &[&m[..cut], &m[cut..]]), theirs(&key, &[&m]));
        }
    }
}
