//! The chamber count n, the vector of n chamber pressures, and the tip's coordinate
//! count m.
//!
//! An actuator has n = 1..=[`MAX_CHANNELS`] pressure channels (the paper's has three,
//! evenly spaced bellows). [`Pressures`] holds n values on the stack, so a control step
//! moves them without allocating, and a model, a dataset and a plant agree on n through
//! [`Channels`], which only holds a valid count.
//!
//! The hot kernels (the static map's Jacobian, the inversion, the PI) are written once over
//! `const N` and entered through [`with_channels!`](crate::with_channels): the n = 3 path
//! is the same fixed-size code as before any other n existed.

use std::fmt;
use std::ops::{Add, AddAssign, Div, Index, IndexMut, Mul, Neg, Sub, SubAssign};

use nalgebra::SVector;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// The most pressure channels an actuator may have.
pub const MAX_CHANNELS: usize = 8;

/// A chamber count in `1..=MAX_CHANNELS`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Channels(u8);

/// A chamber count outside `1..=MAX_CHANNELS`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{found} pressure channels: softctl handles 1 to {MAX_CHANNELS}")]
pub struct ChannelsError {
    /// The count given.
    pub found: usize,
}

impl Channels {
    /// The paper's actuator: three bellows.
    pub const THREE: Self = Self(3);

    /// `n` chambers, if `1 ≤ n ≤ MAX_CHANNELS`.
    pub fn new(n: usize) -> Result<Self, ChannelsError> {
        if (1..=MAX_CHANNELS).contains(&n) {
            Ok(Self(n as u8))
        } else {
            Err(ChannelsError { found: n })
        }
    }

    /// The count.
    pub fn get(self) -> usize {
        self.0 as usize
    }
}

impl fmt::Display for Channels {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

impl Serialize for Channels {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u64(self.0 as u64)
    }
}

impl<'de> Deserialize<'de> for Channels {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let n = u64::deserialize(d)?;
        Channels::new(usize::try_from(n).unwrap_or(usize::MAX)).map_err(serde::de::Error::custom)
    }
}

/// The number m of tip coordinates an actuator's position measurement has: 2 (a planar
/// tip, `x, y`) or 3 (`x, y, z`).
///
/// A planar tip is held in a `Vector3` with `z = 0` (docs/conventions.md, "Outputs"):
/// geometry, logs and references stay three-dimensional, and every fit, score and
/// stability analysis uses the first m coordinates only.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Outputs(u8);

/// A tip coordinate count other than 2 or 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{found} tip coordinates: softctl handles 2 (x, y) or 3 (x, y, z)")]
pub struct OutputsError {
    /// The count given.
    pub found: usize,
}

impl Outputs {
    /// A tip in space: x, y, z.
    pub const SPATIAL: Self = Self(3);
    /// A tip in a plane: x, y.
    pub const PLANAR: Self = Self(2);

    /// `m` tip coordinates, if m is 2 or 3.
    pub fn new(m: usize) -> Result<Self, OutputsError> {
        match m {
            2 | 3 => Ok(Self(m as u8)),
            _ => Err(OutputsError { found: m }),
        }
    }

    /// The count m.
    pub fn get(self) -> usize {
        self.0 as usize
    }
}

impl fmt::Display for Outputs {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

impl Serialize for Outputs {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u64(self.0 as u64)
    }
}

impl<'de> Deserialize<'de> for Outputs {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let m = u64::deserialize(d)?;
        Outputs::new(usize::try_from(m).unwrap_or(usize::MAX)).map_err(serde::de::Error::custom)
    }
}

/// Runs `$body` with `const $n: usize` equal to the chamber count `$channels`
/// ([`Channels`]): the one place a runtime n becomes a compile-time one.
///
/// ```
/// use softctl_core::chambers::Channels;
/// fn width<const N: usize>() -> usize { N }
/// let c = Channels::new(6).unwrap();
/// assert_eq!(softctl_core::with_channels!(c, N => width::<N>()), 6);
/// ```
#[macro_export]
macro_rules! with_channels {
    ($channels:expr, $n:ident => $body:expr) => {
        match $crate::chambers::Channels::get($channels) {
            1 => {
                const $n: usize = 1;
                $body
            }
            2 => {
                const $n: usize = 2;
                $body
            }
            3 => {
                const $n: usize = 3;
                $body
            }
            4 => {
                const $n: usize = 4;
                $body
            }
            5 => {
                const $n: usize = 5;
                $body
            }
            6 => {
                const $n: usize = 6;
                $body
            }
            7 => {
                const $n: usize = 7;
                $body
            }
            _ => {
                const $n: usize = 8;
                $body
            }
        }
    };
}

/// n chamber pressures (or any per-chamber quantity: a scaled pressure, a gradient), kPa
/// unless said otherwise, held on the stack.
///
/// Arithmetic is element-wise and needs equal counts (a mismatch is a bug, caught by a
/// debug assertion). Serialises as a sequence of n numbers.
#[derive(Clone, Copy, PartialEq)]
pub struct Pressures {
    v: [f64; MAX_CHANNELS],
    n: Channels,
}

impl Pressures {
    /// n zeros.
    pub fn zeros(n: Channels) -> Self {
        Self::repeat(n, 0.0)
    }

    /// n copies of `value`.
    pub fn repeat(n: Channels, value: f64) -> Self {
        let mut v = [0.0; MAX_CHANNELS];
        v[..n.get()].fill(value);
        Self { v, n }
    }

    /// The values of `values`, if there are 1 to [`MAX_CHANNELS`] of them.
    pub fn from_slice(values: &[f64]) -> Result<Self, ChannelsError> {
        let n = Channels::new(values.len())?;
        let mut v = [0.0; MAX_CHANNELS];
        v[..values.len()].copy_from_slice(values);
        Ok(Self { v, n })
    }

    /// Three pressures (the paper's actuator).
    pub fn three(values: [f64; 3]) -> Self {
        let mut v = [0.0; MAX_CHANNELS];
        v[..3].copy_from_slice(&values);
        Self {
            v,
            n: Channels::THREE,
        }
    }

    /// `f(i)` for each chamber `i < n`.
    pub fn from_fn(n: Channels, mut f: impl FnMut(usize) -> f64) -> Self {
        let mut v = [0.0; MAX_CHANNELS];
        for (i, x) in v[..n.get()].iter_mut().enumerate() {
            *x = f(i);
        }
        Self { v, n }
    }

    /// The values of a fixed-size vector.
    pub fn from_fixed<const N: usize>(p: &SVector<f64, N>) -> Self {
        const { assert!(N >= 1 && N <= MAX_CHANNELS) };
        let mut v = [0.0; MAX_CHANNELS];
        v[..N].copy_from_slice(p.as_slice());
        Self {
            v,
            n: Channels(N as u8),
        }
    }

    /// The values as a fixed-size vector of `N = n` entries.
    pub fn fixed<const N: usize>(&self) -> SVector<f64, N> {
        debug_assert_eq!(N, self.len(), "a {}-chamber vector read as {N}", self.len());
        SVector::from_fn(|i, _| self.v[i])
    }

    /// The chamber count.
    pub fn channels(&self) -> Channels {
        self.n
    }

    /// n.
    pub fn len(&self) -> usize {
        self.n.get()
    }

    /// Never: there is at least one chamber.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The n values.
    pub fn as_slice(&self) -> &[f64] {
        &self.v[..self.n.get()]
    }

    /// The n values, mutable.
    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        let n = self.n.get();
        &mut self.v[..n]
    }

    /// The values, in order.
    pub fn iter(&self) -> std::slice::Iter<'_, f64> {
        self.as_slice().iter()
    }

    /// `f` of each value.
    pub fn map(&self, mut f: impl FnMut(f64) -> f64) -> Self {
        let mut out = *self;
        for x in out.as_mut_slice() {
            *x = f(*x);
        }
        out
    }

    /// `f` of each pair of values of `self` and `other`.
    pub fn zip_map(&self, other: &Self, mut f: impl FnMut(f64, f64) -> f64) -> Self {
        debug_assert_eq!(self.n, other.n);
        let mut out = *self;
        for (x, y) in out.as_mut_slice().iter_mut().zip(other.as_slice()) {
            *x = f(*x, *y);
        }
        out
    }

    /// Σ xᵢ yᵢ.
    pub fn dot(&self, other: &Self) -> f64 {
        debug_assert_eq!(self.n, other.n);
        self.iter().zip(other.iter()).map(|(a, b)| a * b).sum()
    }

    /// The Euclidean norm.
    pub fn norm(&self) -> f64 {
        self.dot(self).sqrt()
    }

    /// The largest |xᵢ|.
    pub fn amax(&self) -> f64 {
        self.iter().fold(0.0, |m, x| m.max(x.abs()))
    }

    /// The largest value.
    pub fn max(&self) -> f64 {
        self.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    }

    /// The smallest value.
    pub fn min(&self) -> f64 {
        self.iter().copied().fold(f64::INFINITY, f64::min)
    }

    /// Whether every value is finite.
    pub fn is_finite(&self) -> bool {
        self.iter().all(|x| x.is_finite())
    }
}

impl<const N: usize> From<SVector<f64, N>> for Pressures {
    fn from(p: SVector<f64, N>) -> Self {
        Self::from_fixed(&p)
    }
}

impl<'a> IntoIterator for &'a Pressures {
    type Item = &'a f64;
    type IntoIter = std::slice::Iter<'a, f64>;
    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

impl fmt::Debug for Pressures {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.as_slice().fmt(f)
    }
}

impl Index<usize> for Pressures {
    type Output = f64;
    fn index(&self, i: usize) -> &f64 {
        &self.as_slice()[i]
    }
}

impl IndexMut<usize> for Pressures {
    fn index_mut(&mut self, i: usize) -> &mut f64 {
        &mut self.as_mut_slice()[i]
    }
}

impl Add for Pressures {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        self.zip_map(&o, |a, b| a + b)
    }
}

impl Sub for Pressures {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        self.zip_map(&o, |a, b| a - b)
    }
}

impl AddAssign for Pressures {
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}

impl SubAssign for Pressures {
    fn sub_assign(&mut self, o: Self) {
        *self = *self - o;
    }
}

impl Mul<f64> for Pressures {
    type Output = Self;
    fn mul(self, k: f64) -> Self {
        self.map(|a| a * k)
    }
}

impl Div<f64> for Pressures {
    type Output = Self;
    fn div(self, k: f64) -> Self {
        self.map(|a| a / k)
    }
}

impl Neg for Pressures {
    type Output = Self;
    fn neg(self) -> Self {
        self.map(|a| -a)
    }
}

impl Serialize for Pressures {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.as_slice().serialize(s)
    }
}

impl<'de> Deserialize<'de> for Pressures {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Vec::<f64>::deserialize(d)?;
        Pressures::from_slice(&v).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // sums of small integers and halves: exact
mod tests {
    use super::*;

    #[test]
    fn counts_outside_one_to_eight_are_refused() {
        assert!(Channels::new(0).is_err());
        assert!(Channels::new(9).is_err());
        assert_eq!(Channels::new(8).unwrap().get(), 8);
        assert!(Pressures::from_slice(&[]).is_err());
        assert!(Pressures::from_slice(&[1.0; 9]).is_err());
        let e = serde_json::from_str::<Pressures>("[1,2,3,4,5,6,7,8,9]").unwrap_err();
        assert!(e.to_string().contains("9 pressure channels"), "{e}");
    }

    #[test]
    fn arithmetic_is_elementwise_over_the_n_values_only() {
        let a = Pressures::from_slice(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        let b = Pressures::repeat(a.channels(), 0.5);
        assert_eq!((a + b).as_slice(), &[1.5, 2.5, 3.5, 4.5]);
        assert_eq!((a - b * 2.0).as_slice(), &[0.0, 1.0, 2.0, 3.0]);
        assert_eq!(a.dot(&a), 30.0);
        assert_eq!(a.amax(), 4.0);
        let f: SVector<f64, 4> = a.fixed();
        assert_eq!(Pressures::from_fixed(&f), a);
        assert_eq!(serde_json::to_string(&a).unwrap(), "[1.0,2.0,3.0,4.0]");
        let back: Pressures = serde_json::from_str("[1.0,2.0,3.0,4.0]").unwrap();
        assert_eq!(back, a);
    }

    #[test]
    fn the_dispatch_reaches_every_count() {
        fn n<const N: usize>() -> usize {
            N
        }
        for k in 1..=MAX_CHANNELS {
            let c = Channels::new(k).unwrap();
            assert_eq!(crate::with_channels!(c, N => n::<N>()), k);
        }
    }
}
