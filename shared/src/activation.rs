//! Node activation functions.
//!
//! All of them go through the pure-Rust `libm` so that a network gives the same bits on
//! every host (the system libm is not guaranteed to).

use serde::{Deserialize, Serialize};

/// The function a node applies to `bias + sum(weight * input)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `2 * tanh(x)`, range (-2, 2): the reference report's activation.
    TwoTanh,
    /// `1 / (1 + exp(-4.9 x))`, range (0, 1): the 2002 NEAT paper's steepened sigmoid.
    SteepSigmoid,
    /// `tanh(x)`, range (-1, 1).
    Tanh,
    /// `1 / (1 + exp(-x))`, range (0, 1).
    Sigmoid,
    /// `max(0, x)`.
    Relu,
    /// `x`.
    Identity,
}

impl Activation {
    /// Every activation, in a fixed order (used by docs, exports and tests).
    pub const ALL: [Activation; 6] = [
        Activation::TwoTanh,
        Activation::SteepSigmoid,
        Activation::Tanh,
        Activation::Sigmoid,
        Activation::Relu,
        Activation::Identity,
    ];

    /// Applies the function.
    #[inline]
    pub fn apply(self, x: f64) -> f64 {
        match self {
            Activation::TwoTanh => 2.0 * libm::tanh(x),
            Activation::SteepSigmoid => 1.0 / (1.0 + libm::exp(-4.9 * x)),
            Activation::Tanh => libm::tanh(x),
            Activation::Sigmoid => 1.0 / (1.0 + libm::exp(-x)),
            Activation::Relu => x.max(0.0),
            Activation::Identity => x,
        }
    }

    /// The open interval of the function's values, for the bounded ones. Tasks that
    /// want an output in [0, 1] rescale it from this range.
    pub fn range(self) -> Option<(f64, f64)> {
        match self {
            Activation::TwoTanh => Some((-2.0, 2.0)),
            Activation::SteepSigmoid | Activation::Sigmoid => Some((0.0, 1.0)),
            Activation::Tanh => Some((-1.0, 1.0)),
            Activation::Relu | Activation::Identity => None,
        }
    }

    /// Maps a value from the function's range onto [0, 1] (clamped; unbounded functions
    /// are clamped only). A NaN stays NaN.
    pub fn to_unit(self, value: f64) -> f64 {
        match self.range() {
            Some((lo, hi)) => ((value - lo) / (hi - lo)).clamp(0.0, 1.0),
            None => value.clamp(0.0, 1.0),
        }
    }

    /// The name used in config files and exports.
    pub fn name(self) -> &'static str {
        match self {
            Activation::TwoTanh => "two_tanh",
            Activation::SteepSigmoid => "steep_sigmoid",
            Activation::Tanh => "tanh",
            Activation::Sigmoid => "sigmoid",
            Activation::Relu => "relu",
            Activation::Identity => "identity",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        assert_eq!(Activation::TwoTanh.apply(0.0), 0.0);
        assert!((Activation::TwoTanh.apply(10.0) - 2.0).abs() < 1e-6);
        assert_eq!(Activation::SteepSigmoid.apply(0.0), 0.5);
        assert!(Activation::SteepSigmoid.apply(1.0) > Activation::Sigmoid.apply(1.0));
        assert_eq!(Activation::Relu.apply(-3.0), 0.0);
        assert_eq!(Activation::Identity.apply(-3.0), -3.0);
        assert!((Activation::Tanh.apply(0.5) - 0.5f64.tanh()).abs() < 1e-15);
    }

    #[test]
    fn names_round_trip_through_serde() {
        for a in Activation::ALL {
            let json = serde_json::to_string(&a).unwrap();
            assert_eq!(json, format!("\"{}\"", a.name()));
            let back: Activation = serde_json::from_str(&json).unwrap();
            assert_eq!(back, a);
        }
    }
}
