//! The structure-aware mutator: each case is a seed of the target's corpus with a few mutations
//! (bit flips, byte sets, inserts, deletes, duplicated ranges, splices with another seed,
//! truncations, numbers replaced by edge values, dictionary tokens, a line repeated many times),
//! or random bytes.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// How a target reads its input: text formats get number-token edits, binary ones word edits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    Text,
    Binary,
}

/// The largest text input a mutation grows (the seeds themselves may be larger): long enough
/// for thousands of rows or items, short enough to keep cases fast.
pub const MAX_GROWN: usize = 1 << 14;
/// A binary input grows at most this much past its largest seed (a wire message reads only its
/// own size).
pub const BINARY_SLACK: usize = 64;

/// Numbers a text format should refuse or handle: signed zero, NaN and infinities in the
/// spellings Rust and TOML accept, the float and integer limits and one past them, huge counts.
pub const TEXT_EDGES: &[&str] = &[
    "-0",
    "-0.0",
    "0",
    "-1",
    "1",
    "NaN",
    "nan",
    "+nan",
    "-nan",
    "inf",
    "-inf",
    "+inf",
    "infinity",
    "1e308",
    "-1e308",
    "1e309",
    "1e-320",
    "1e-45",
    "3.4028235e38",
    "3.5e38",
    "1e30",
    "4294967295",
    "4294967296",
    "2147483647",
    "-2147483648",
    "9223372036854775807",
    "-9223372036854775808",
    "18446744073709551615",
    "18446744073709551616",
    "99999999999999999999999999",
    "1000000000",
    "0x7fffffff",
    "1_000",
    "1e",
    ".",
    "-",
    "",
];

/// Bytes that delimit something in one of the formats.
const SPECIAL_BYTES: &[u8] = b"\0\n\r\t ,;:.-+x#=\"'[]{}\\e0";

/// Seeded mutator over one target's seeds.
pub struct Mutator {
    rng: StdRng,
    kind: InputKind,
    seeds: Vec<Vec<u8>>,
    dict: Vec<Vec<u8>>,
    /// The largest input a mutation grows.
    limit: usize,
}

impl Mutator {
    /// A mutator for `seeds` (at least one; an empty list mutates the empty input). The dictionary
    /// is every word and punctuation run of the seeds, for token inserts.
    pub fn new(seed: u64, kind: InputKind, seeds: Vec<Vec<u8>>) -> Self {
        let seeds = if seeds.is_empty() {
            vec![Vec::new()]
        } else {
            seeds
        };
        let mut dict: Vec<Vec<u8>> = Vec::new();
        if kind == InputKind::Text {
            for s in &seeds {
                for tok in tokens(s) {
                    if tok.len() <= 32 && !dict.iter().any(|d| d == tok) && dict.len() < 4096 {
                        dict.push(tok.to_vec());
                    }
                }
            }
        }
        let limit = match kind {
            InputKind::Text => MAX_GROWN,
            InputKind::Binary => seeds.iter().map(Vec::len).max().unwrap_or(0) + BINARY_SLACK,
        };
        Self {
            rng: StdRng::seed_from_u64(seed),
            kind,
            seeds,
            dict,
            limit,
        }
    }

    /// The next case into `out` (cleared first).
    pub fn next_case(&mut self, out: &mut Vec<u8>) {
        out.clear();
        if self.rng.random_ratio(1, 16) {
            self.random_bytes(out);
            return;
        }
        let i = self.rng.random_range(0..self.seeds.len());
        out.extend_from_slice(&self.seeds[i]);
        // Mostly few mutations (inputs stay close to valid and reach deep checks), sometimes many.
        let n = if self.rng.random_ratio(1, 8) {
            self.rng.random_range(8..64)
        } else {
            self.rng.random_range(1..=4)
        };
        for _ in 0..n {
            self.mutate_once(out);
        }
    }

    fn random_bytes(&mut self, out: &mut Vec<u8>) {
        let len = self.rng.random_range(0..=512usize);
        let printable = self.kind == InputKind::Text && self.rng.random_bool(0.5);
        for _ in 0..len {
            let b = if printable {
                self.rng.random_range(0x20u8..0x7f)
            } else {
                self.rng.random()
            };
            out.push(b);
        }
    }

    fn pos(&mut self, len: usize) -> usize {
        self.rng.random_range(0..=len)
    }

    fn mutate_once(&mut self, buf: &mut Vec<u8>) {
        let op = self.rng.random_range(0..13u32);
        match op {
            0 if !buf.is_empty() => {
                let i = self.rng.random_range(0..buf.len());
                buf[i] ^= 1 << self.rng.random_range(0..8);
            }
            1 if !buf.is_empty() => {
                let i = self.rng.random_range(0..buf.len());
                buf[i] = if self.rng.random_bool(0.5) {
                    SPECIAL_BYTES[self.rng.random_range(0..SPECIAL_BYTES.len())]
                } else {
                    self.rng.random()
                };
            }
            2 => {
                let at = self.pos(buf.len());
                let n = self.rng.random_range(1..=8);
                let bytes: Vec<u8> = (0..n).map(|_| self.rng.random()).collect();
                insert(buf, at, &bytes, self.limit);
            }
            3 if !buf.is_empty() => {
                let a = self.rng.random_range(0..buf.len());
                let n = self.rng.random_range(1..=(buf.len() - a).min(64));
                buf.drain(a..a + n);
            }
            4 if !buf.is_empty() => {
                let a = self.rng.random_range(0..buf.len());
                let n = self.rng.random_range(1..=(buf.len() - a).min(64));
                let chunk = buf[a..a + n].to_vec();
                let at = self.pos(buf.len());
                insert(buf, at, &chunk, self.limit);
            }
            5 => {
                let other = &self.seeds[self.rng.random_range(0..self.seeds.len())];
                let cut = self.rng.random_range(0..=buf.len());
                let from = self.rng.random_range(0..=other.len());
                buf.truncate(cut);
                let room = self.limit.saturating_sub(buf.len());
                let end = other.len().min(from + room);
                buf.extend_from_slice(&other[from..end]);
            }
            6 => {
                let cut = self.pos(buf.len());
                buf.truncate(cut);
            }
            7 | 8 => match self.kind {
                InputKind::Text => self.replace_number(buf),
                InputKind::Binary => self.overwrite_word(buf),
            },
            9 if !self.dict.is_empty() => {
                let tok = self.dict[self.rng.random_range(0..self.dict.len())].clone();
                let at = self.pos(buf.len());
                insert(buf, at, &tok, self.limit);
            }
            10 if self.rng.random_ratio(1, 4) => self.repeat_line(buf),
            11 => {
                let edge = TEXT_EDGES[self.rng.random_range(0..TEXT_EDGES.len())];
                let at = self.pos(buf.len());
                insert(buf, at, edge.as_bytes(), self.limit);
            }
            _ => {
                if self.kind == InputKind::Binary {
                    self.overwrite_word(buf);
                } else if !buf.is_empty() {
                    let i = self.rng.random_range(0..buf.len());
                    buf[i] = self.rng.random();
                }
            }
        }
    }

    /// Replaces one number-like token (digits, sign, dot, exponent) with an edge value.
    fn replace_number(&mut self, buf: &mut Vec<u8>) {
        let spans = number_spans(buf);
        let edge = TEXT_EDGES[self.rng.random_range(0..TEXT_EDGES.len())].as_bytes();
        if spans.is_empty() {
            let at = self.pos(buf.len());
            insert(buf, at, edge, self.limit);
            return;
        }
        let (a, b) = spans[self.rng.random_range(0..spans.len())];
        buf.splice(a..b, edge.iter().copied());
    }

    /// Overwrites an aligned 1, 2, 4 or 8-byte word with an edge value: 0, 1, small counts around
    /// the capacities, the integer limits, -1, and the f32/f64 bit patterns of NaN, +-inf, -0,
    /// 1e30 and the largest finite values.
    fn overwrite_word(&mut self, buf: &mut [u8]) {
        let width = [1usize, 2, 4, 4, 4, 8, 8][self.rng.random_range(0..7)];
        if buf.len() < width {
            return;
        }
        let at = self.rng.random_range(0..=(buf.len() - width) / width) * width;
        let v: u64 = match width {
            8 => {
                const W: &[u64] = &[
                    0,
                    1,
                    u64::MAX,
                    i64::MAX as u64,
                    1 << 63,
                    0x7ff8_0000_0000_0000,
                    0x7ff0_0000_0000_0000,
                    0xfff0_0000_0000_0000,
                    0x7fef_ffff_ffff_ffff,
                    u32::MAX as u64,
                    1 << 32,
                ];
                W[self.rng.random_range(0..W.len())]
            }
            4 => {
                const W: &[u32] = &[
                    0,
                    1,
                    2,
                    31,
                    32,
                    33,
                    255,
                    256,
                    257,
                    1023,
                    1024,
                    1025,
                    u32::MAX,
                    i32::MAX as u32,
                    1 << 31,
                    0x7fc0_0000, // NaN
                    0xffc0_0000, // -NaN
                    0x7f80_0000, // inf
                    0xff80_0000, // -inf
                    0x8000_0000, // -0.0
                    0x7149_f2ca, // 1e30
                    0x7f7f_ffff, // f32::MAX
                    0x0000_0001, // smallest subnormal
                    0x3f80_0000, // 1.0
                    0xbf80_0000, // -1.0
                ];
                W[self.rng.random_range(0..W.len())] as u64
            }
            2 => [0u64, 1, 0x7fff, 0x8000, 0xffff][self.rng.random_range(0..5)],
            _ => [0u64, 1, 2, 3, 0x7f, 0x80, 0xff][self.rng.random_range(0..7)],
        };
        buf[at..at + width].copy_from_slice(&v.to_le_bytes()[..width]);
    }

    /// Repeats one line of the input many times (long files, huge counts of items).
    fn repeat_line(&mut self, buf: &mut Vec<u8>) {
        if buf.is_empty() {
            return;
        }
        let i = self.rng.random_range(0..buf.len());
        let start = buf[..i]
            .iter()
            .rposition(|&b| b == b'\n')
            .map_or(0, |p| p + 1);
        let end = buf[i..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(buf.len(), |p| i + p + 1);
        let line = buf[start..end].to_vec();
        if line.is_empty() {
            return;
        }
        let times = self.rng.random_range(2..=200usize);
        let room = self.limit.saturating_sub(buf.len()) / line.len();
        let times = times.min(room);
        let mut rep = Vec::with_capacity(line.len() * times);
        for _ in 0..times {
            rep.extend_from_slice(&line);
        }
        insert(buf, end, &rep, self.limit);
    }
}

fn insert(buf: &mut Vec<u8>, at: usize, bytes: &[u8], limit: usize) {
    if buf.len() + bytes.len() > limit {
        return;
    }
    buf.splice(at..at, bytes.iter().copied());
}

/// Runs of number-like bytes: `[0-9+-.eE]` starting at a digit, sign or dot.
fn number_spans(buf: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < buf.len() {
        if buf[i].is_ascii_digit() {
            let mut a = i;
            if a > 0 && (buf[a - 1] == b'-' || buf[a - 1] == b'+') {
                a -= 1;
            }
            let mut b = i;
            while b < buf.len() && matches!(buf[b], b'0'..=b'9' | b'.' | b'e' | b'E' | b'_') {
                b += 1;
            }
            out.push((a, b));
            i = b;
        } else {
            i += 1;
        }
    }
    out
}

/// Words (alphanumeric and `_`) and runs of punctuation of a text.
fn tokens(s: &[u8]) -> impl Iterator<Item = &[u8]> {
    let class = |b: u8| {
        if b.is_ascii_alphanumeric() || b == b'_' {
            1
        } else if b.is_ascii_whitespace() {
            0
        } else {
            2
        }
    };
    let mut i = 0;
    std::iter::from_fn(move || {
        while i < s.len() && class(s[i]) == 0 {
            i += 1;
        }
        if i >= s.len() {
            return None;
        }
        let c = class(s[i]);
        let a = i;
        while i < s.len() && class(s[i]) == c {
            i += 1;
        }
        Some(&s[a..i])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cases_are_seeded_and_varied() {
        let seeds = vec![b"x,y\n1.5,2\n".to_vec(), b"a = 3\n".to_vec()];
        let run = |seed| {
            let mut m = Mutator::new(seed, InputKind::Text, seeds.clone());
            let mut buf = Vec::new();
            (0..200)
                .map(|_| {
                    m.next_case(&mut buf);
                    buf.clone()
                })
                .collect::<Vec<_>>()
        };
        let a = run(7);
        assert_eq!(a, run(7), "the same seed gives the same cases");
        assert_ne!(a, run(8));
        let distinct: std::collections::HashSet<_> = a.iter().collect();
        assert!(distinct.len() > 150, "{} distinct of 200", distinct.len());
        assert!(a.iter().all(|c| c.len() <= MAX_GROWN));
        assert!(
            a.iter().any(|c| TEXT_EDGES[5..]
                .iter()
                .any(|e| !e.is_empty() && c.windows(e.len()).any(|w| w == e.as_bytes()))),
            "some case carries an edge value"
        );
    }

    #[test]
    fn number_spans_find_signed_floats() {
        let s = b"a=-1.5e3, b=7";
        let spans = number_spans(s);
        assert_eq!(spans, vec![(2, 8), (12, 13)]);
    }
}
