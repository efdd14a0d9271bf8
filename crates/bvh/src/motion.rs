//! The channel values of a clip, frame after frame: plain doubles, or, for a long clip whose
//! values are short decimals (nearly every BVH file), 32-bit decimal codes that give back
//! exactly the same doubles in half the memory.
//!
//! A value `v` is held as an integer `m` and a decimal count `k` with `m / 10^k == v` bit for
//! bit: the division of two doubles is correctly rounded, so `m / 10^k` is the double nearest the
//! decimal, which is what the parser made of its text. Two layouts: one `k` (0..=9) per channel
//! column and a 32-bit `m` per value (fixed-point writers: `%.6f`), or a `k` (0..=22) in each
//! value's low 5 bits beside a 27-bit `m` (`%g` writers: six significant digits, tiny values
//! as `5.1072e-06`). Every code is checked by decoding it when it is stored; a clip that fits
//! neither layout stays plain.

use std::borrow::Cow;

/// Exact powers of ten, the divisors of the decimal codes.
const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// The most decimals a compact column holds.
pub const MAX_DECIMALS: u8 = 9;

/// The code standing for -0.0 in both layouts (real mantissas stay within +-i32::MAX, and
/// within +-(2^26 - 1) beside a decimal count).
const NEG_ZERO: i32 = i32::MIN;

/// The largest mantissa held beside its own decimal count (seven digits).
const MAX_OWN: i32 = (1 << 26) - 1;

/// The channel values of a clip, `channels` per frame.
#[derive(Clone, Debug, Default)]
pub struct Motion {
    channels: usize,
    store: Store,
}

#[derive(Clone, Debug)]
enum Store {
    Plain(Vec<f64>),
    /// One decimal count per column.
    Columns {
        /// `10^k` of each column.
        pow: Vec<f64>,
        /// The mantissas, frame after frame.
        m: Vec<i32>,
    },
    /// Each value with its own decimal count ([`encode_own`]), frame after frame.
    Own(Vec<i32>),
}

impl Default for Store {
    fn default() -> Store {
        Store::Plain(Vec::new())
    }
}

/// The mantissa of `v` at `k` decimals, when it decodes to `v` exactly.
pub fn encode(v: f64, k: u8) -> Option<i32> {
    if v == 0.0 && v.is_sign_negative() {
        return Some(NEG_ZERO);
    }
    let pow = *POW10.get(usize::from(k)).filter(|_| k <= MAX_DECIMALS)?;
    let m = (v * pow).round();
    // (NaN fails this too)
    if m.is_nan() || m.abs() > f64::from(i32::MAX) {
        return None;
    }
    let m = m as i32;
    (decode(m, pow).to_bits() == v.to_bits()).then_some(m)
}

/// The fewest decimals at which `v` is held exactly (None beyond [`MAX_DECIMALS`]).
pub fn decimals(v: f64) -> Option<u8> {
    (0..=MAX_DECIMALS).find(|&k| encode(v, k).is_some())
}

/// `v` as a mantissa of at most 27 bits and its own decimal count (0..=22) in one code, when
/// that decodes to `v` exactly.
pub fn encode_own(v: f64) -> Option<i32> {
    if v == 0.0 && v.is_sign_negative() {
        return Some(NEG_ZERO);
    }
    (0..POW10.len()).find_map(|k| {
        let m = (v * POW10[k]).round();
        if m.is_nan() || m.abs() > f64::from(MAX_OWN) {
            return None;
        }
        let code = ((m as i32) << 5) | k as i32;
        (decode_own(code).to_bits() == v.to_bits()).then_some(code)
    })
}

/// The value of mantissa `m` in a column of divisor `pow`.
#[inline]
fn decode(m: i32, pow: f64) -> f64 {
    if m == NEG_ZERO {
        -0.0
    } else {
        f64::from(m) / pow
    }
}

/// The value of a code of [`encode_own`].
#[inline]
fn decode_own(code: i32) -> f64 {
    if code == NEG_ZERO {
        -0.0
    } else {
        f64::from(code >> 5) / POW10[(code & 31) as usize]
    }
}

impl Motion {
    /// Clips with at least this many values are held compact when they can be (32 MiB as
    /// doubles); shorter ones stay plain, where reading a value costs nothing.
    pub const COMPACT_FROM: usize = 1 << 22;

    /// Plain values, `channels` per frame.
    pub fn new(channels: usize, values: Vec<f64>) -> Motion {
        Motion {
            channels,
            store: Store::Plain(values),
        }
    }

    /// Compact values: mantissas `m`, `channels` per frame, column `c` with `decimals[c]`
    /// decimals; None when a decimal count is over [`MAX_DECIMALS`] or the lengths disagree.
    pub fn from_mantissas(decimals: &[u8], m: Vec<i32>) -> Option<Motion> {
        let channels = decimals.len();
        if channels == 0 || m.len() % channels != 0 {
            return None;
        }
        let pow = decimals
            .iter()
            .map(|&k| (k <= MAX_DECIMALS).then(|| POW10[usize::from(k)]))
            .collect::<Option<Vec<f64>>>()?;
        Some(Motion {
            channels,
            store: Store::Columns { pow, m },
        })
    }

    /// Compact values: codes of [`encode_own`], `channels` per frame; None when the lengths
    /// disagree.
    pub fn from_own_codes(channels: usize, codes: Vec<i32>) -> Option<Motion> {
        (channels > 0 && codes.len() % channels == 0).then_some(Motion {
            channels,
            store: Store::Own(codes),
        })
    }

    /// The same values held compact when they can be (see the module), else unchanged.
    pub fn compact(self) -> Motion {
        let Store::Plain(values) = &self.store else {
            return self;
        };
        let n = self.channels;
        if n == 0 {
            return self;
        }
        let columns = || {
            let mut ks = vec![0u8; n];
            for row in values.chunks(n) {
                for (k, &v) in ks.iter_mut().zip(row) {
                    *k = (*k).max(decimals(v)?);
                }
            }
            let mut m = Vec::with_capacity(values.len());
            for row in values.chunks(n) {
                for (&k, &v) in ks.iter().zip(row) {
                    m.push(encode(v, k)?);
                }
            }
            Motion::from_mantissas(&ks, m)
        };
        let own = || {
            let codes = values
                .iter()
                .map(|&v| encode_own(v))
                .collect::<Option<Vec<i32>>>()?;
            Motion::from_own_codes(n, codes)
        };
        columns().or_else(own).unwrap_or(self)
    }

    /// True when the values are held as decimal codes.
    pub fn is_compact(&self) -> bool {
        !matches!(self.store, Store::Plain(_))
    }

    /// Values per frame.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        match &self.store {
            Store::Plain(v) => v.len(),
            Store::Columns { m, .. } | Store::Own(m) => m.len(),
        }
    }

    /// True when there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Bytes the values take.
    pub fn bytes(&self) -> usize {
        match &self.store {
            Store::Plain(v) => v.len() * 8,
            Store::Columns { m, .. } | Store::Own(m) => m.len() * 4,
        }
    }

    /// Value `c` of frame `i`.
    #[inline]
    pub fn value(&self, i: usize, c: usize) -> f64 {
        self.at(i * self.channels + c)
    }

    /// Value number `k` (frame after frame).
    #[inline]
    pub fn at(&self, k: usize) -> f64 {
        match &self.store {
            Store::Plain(v) => v[k],
            Store::Columns { pow, m } => decode(m[k], pow[k % self.channels]),
            Store::Own(m) => decode_own(m[k]),
        }
    }

    /// Values `cols` of frame `i` (borrowed when plain).
    pub fn values(&self, i: usize, cols: std::ops::Range<usize>) -> Cow<'_, [f64]> {
        let base = i * self.channels;
        match &self.store {
            Store::Plain(v) => Cow::Borrowed(&v[base + cols.start..base + cols.end]),
            _ => Cow::Owned(cols.map(|c| self.at(base + c)).collect::<Vec<f64>>()),
        }
    }

    /// Calls `f` with values `cols` of frame `i`, decoded on the stack when compact (no
    /// allocation for up to 16 values).
    #[inline]
    pub fn with_values<R>(
        &self,
        i: usize,
        cols: std::ops::Range<usize>,
        f: impl FnOnce(&[f64]) -> R,
    ) -> R {
        let base = i * self.channels;
        match &self.store {
            Store::Plain(v) => f(&v[base + cols.start..base + cols.end]),
            _ if cols.len() <= 16 => {
                let mut buf = [0.0f64; 16];
                for (b, c) in buf.iter_mut().zip(cols.clone()) {
                    *b = self.at(base + c);
                }
                f(&buf[..cols.len()])
            }
            _ => f(&self.values(i, cols)),
        }
    }

    /// The values of frame `i` (borrowed when plain).
    pub fn row(&self, i: usize) -> Cow<'_, [f64]> {
        self.values(i, 0..self.channels)
    }

    /// The values of frame `i`, decoded into `buf` when compact.
    pub fn row_in<'s>(&'s self, i: usize, buf: &'s mut Vec<f64>) -> &'s [f64] {
        let base = i * self.channels;
        match &self.store {
            Store::Plain(v) => &v[base..base + self.channels],
            _ => {
                buf.clear();
                buf.extend((base..base + self.channels).map(|k| self.at(k)));
                buf
            }
        }
    }

    /// The values of frames `range` alone, held as these are.
    pub fn frames(&self, range: std::ops::Range<usize>) -> Motion {
        let (a, b) = (range.start * self.channels, range.end * self.channels);
        let store = match &self.store {
            Store::Plain(v) => Store::Plain(v[a..b].to_vec()),
            Store::Columns { pow, m } => Store::Columns {
                pow: pow.clone(),
                m: m[a..b].to_vec(),
            },
            Store::Own(m) => Store::Own(m[a..b].to_vec()),
        };
        Motion {
            channels: self.channels,
            store,
        }
    }

    /// Every value as a double, frame after frame.
    pub fn to_vec(&self) -> Vec<f64> {
        match &self.store {
            Store::Plain(v) => v.clone(),
            _ => (0..self.len()).map(|k| self.at(k)).collect(),
        }
    }

    /// The values as plain doubles to change in place (a compact clip is made plain first).
    pub fn plain_mut(&mut self) -> &mut Vec<f64> {
        if self.is_compact() {
            self.store = Store::Plain(self.to_vec());
        }
        match &mut self.store {
            Store::Plain(v) => v,
            _ => unreachable!("made plain above"),
        }
    }
}

/// Equal when every value is equal (`==` on doubles, however each side holds them).
impl PartialEq for Motion {
    fn eq(&self, other: &Motion) -> bool {
        self.channels == other.channels
            && self.len() == other.len()
            && (0..self.len()).all(|k| self.at(k) == other.at(k))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bvh2gltf_core::rng::Rng;

    #[test]
    fn mantissas_give_back_every_short_decimal_bit_for_bit() {
        let mut rng = Rng::new(7);
        let mut held = 0;
        for _ in 0..300_000 {
            let k = (rng.next_u64() % 7) as u32;
            let digits = (rng.next_u64() % 1_000_000_000) as i64;
            let sign = if rng.next_u64() % 2 == 0 { "-" } else { "" };
            let text = format!(
                "{sign}{}.{:0width$}",
                digits / 10i64.pow(k),
                digits % 10i64.pow(k),
                width = k as usize
            );
            let v: f64 = text.parse().expect("a decimal");
            let d = decimals(v).expect("at most 9 decimals");
            assert!(u32::from(d) <= k, "{text}: {d} decimals");
            let m = encode(v, d).expect("encodes at its decimals");
            assert_eq!(
                decode(m, POW10[usize::from(d)]).to_bits(),
                v.to_bits(),
                "{text}"
            );
            // and at every larger count that still fits
            for more in d..=MAX_DECIMALS {
                if let Some(m) = encode(v, more) {
                    assert_eq!(decode(m, POW10[usize::from(more)]).to_bits(), v.to_bits());
                    held += 1;
                }
            }
        }
        assert!(held > 300_000);
        assert_eq!(encode(-0.0, 3), Some(NEG_ZERO));
        assert_eq!(decode(NEG_ZERO, 1e3).to_bits(), (-0.0f64).to_bits());
        assert_eq!(decimals(0.1 + 0.2), None, "not a short decimal");
        assert_eq!(encode(3e9, 0), None, "beyond 32 bits");
        assert_eq!(encode(f64::NAN, 0), None);
    }

    #[test]
    fn own_decimal_codes_give_back_every_six_digit_value_bit_for_bit() {
        let mut rng = Rng::new(11);
        for _ in 0..300_000 {
            // what a `%g` writer prints: six significant digits, exponents for tiny values
            let mag = 10f64.powi((rng.next_u64() % 20) as i32 - 16);
            let x = (rng.unit() * 2.0 - 1.0) * 999.0 * mag;
            let text = format!("{x:.5e}");
            let v: f64 = text.parse().expect("a number");
            if v != 0.0 && v.abs() < 1e-17 {
                // six digits below 1e-17 need over 22 decimals: beyond the codes (such a clip
                // stays plain)
                assert_eq!(encode_own(v), None, "{text}");
                continue;
            }
            let code = encode_own(v).unwrap_or_else(|| panic!("{text}"));
            assert_eq!(decode_own(code).to_bits(), v.to_bits(), "{text}");
        }
        assert_eq!(encode_own(-0.0), Some(NEG_ZERO));
        assert_eq!(decode_own(NEG_ZERO).to_bits(), (-0.0f64).to_bits());
        assert_eq!(
            encode_own(-179.999995),
            None,
            "nine digits need a column of their own"
        );
        assert_eq!(encode_own(0.1 + 0.2), None, "not a short decimal");
        let g = [5.1072e-06, -5.51765e-07, 92.3601, -0.406207, 0.0, 180.0];
        let m = Motion::new(3, g.repeat(10)).compact();
        assert!(m.is_compact(), "a %g clip is held with codes of their own");
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<u64>>();
        assert_eq!(bits(&m.to_vec()), bits(&g.repeat(10)));
        assert_eq!(bits(&m.frames(3..5).to_vec()), bits(&g.repeat(10)[9..15]));
    }

    #[test]
    fn a_compact_clip_reads_as_the_plain_one() {
        let values: Vec<f64> = (0..3000)
            .map(|k| match k % 3 {
                0 => k as f64 * 0.25 - 100.0,
                1 => -((k % 97) as f64) / 1000.0,
                _ => (k % 360) as f64 - 180.0,
            })
            .collect();
        let plain = Motion::new(3, values.clone());
        let compact = plain.clone().compact();
        assert!(compact.is_compact());
        assert_eq!(compact.bytes() * 2, plain.bytes());
        assert_eq!(compact, plain);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<u64>>();
        assert_eq!(bits(&compact.to_vec()), bits(&values));
        for i in [0, 1, 500, 999] {
            assert_eq!(bits(&compact.row(i)), bits(&values[i * 3..i * 3 + 3]));
            let mut buf = Vec::new();
            assert_eq!(
                bits(compact.row_in(i, &mut buf)),
                bits(&values[i * 3..i * 3 + 3])
            );
            compact.with_values(i, 1..3, |v| {
                assert_eq!(bits(v), bits(&values[i * 3 + 1..i * 3 + 3]))
            });
            assert_eq!(compact.value(i, 2).to_bits(), values[i * 3 + 2].to_bits());
        }
        let part = compact.frames(10..20);
        assert!(part.is_compact(), "a part keeps the layout");
        assert_eq!(bits(&part.to_vec()), bits(&values[30..60]));
        // a value that is no short decimal keeps the clip plain
        let mut odd = values;
        odd[1234] = 1.0 / 3.0;
        assert!(!Motion::new(3, odd).compact().is_compact());
        let mut m = compact;
        m.plain_mut()[0] = 5.0;
        assert!(!m.is_compact());
        assert_eq!(m.value(0, 0), 5.0);
    }
}
