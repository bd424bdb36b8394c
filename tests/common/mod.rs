//! What several test files share: a tiny deterministic generator, so that
//! tests need no extra crates and their streams never change, and a horde
//! holding every kind of demon (`kinds`).
#![allow(dead_code)]

pub mod kinds;

/// A 64-bit linear congruential generator (Knuth's MMIX constants).
pub struct Lcg(pub u64);

impl Lcg {
    /// A uniform draw in [0, 1).
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A uniform draw in [-1, 1).
    pub fn symmetric(&mut self) -> f64 {
        2.0 * self.next() - 1.0
    }

    /// A uniform draw in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }

    /// A uniform index in 0..n.
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next() * n as f64) as usize).min(n - 1)
    }

    /// A uniformly chosen item.
    pub fn pick<T: Clone>(&mut self, items: &[T]) -> T {
        items[(self.next() * items.len() as f64) as usize % items.len()].clone()
    }

    /// An index drawn with the given probabilities.
    pub fn sample(&mut self, p: &[f64]) -> usize {
        let u = self.next();
        let mut acc = 0.0;
        for (i, &pi) in p.iter().enumerate() {
            acc += pi;
            if u < acc {
                return i;
            }
        }
        p.len() - 1
    }
}

/// A source of random choices for the input generators: a seeded [`Lcg`],
/// or a [`Tape`] of draws that proptest supplies and shrinks (smaller draws
/// pick earlier options and fewer repetitions, so a failure shrinks to a
/// short input).
pub trait Draw {
    /// A uniform draw in [0, 1).
    fn unit(&mut self) -> f64;

    /// A uniform index in 0..n.
    fn index(&mut self, n: usize) -> usize {
        ((self.unit() * n as f64) as usize).min(n - 1)
    }

    /// A uniformly chosen item.
    fn choose<T: Clone>(&mut self, items: &[T]) -> T {
        items[self.index(items.len())].clone()
    }
}

impl Draw for Lcg {
    fn unit(&mut self) -> f64 {
        self.next()
    }
}

/// Draws read from a list; 0 once it is used up.
pub struct Tape {
    draws: Vec<u16>,
    at: usize,
}

impl Tape {
    /// A tape of `draws`, each read as draw / 65,536.
    pub fn new(draws: Vec<u16>) -> Self {
        Tape { draws, at: 0 }
    }
}

impl Draw for Tape {
    fn unit(&mut self) -> f64 {
        let d = self.draws.get(self.at).copied().unwrap_or(0);
        self.at += 1;
        f64::from(d) / 65_536.0
    }
}
