//! Bit-exact serde for the agent's checkpoint. serde_json's default float parser may be off by
//! one unit in the last place, which would make a resumed run drift from an uninterrupted one.
//! So f64 values are written as strings in Rust's shortest round-trip form (`"0.02"`), and
//! read back with the correctly rounded `str::parse`; plain numbers are accepted on input. The
//! learning parameters are stored as a TOML string, whose float syntax round-trips the same way.

use std::collections::VecDeque;
use std::fmt;

use serde::de::{self, Deserializer, Visitor};
use serde::{Deserialize, Serialize, Serializer};

use crate::task::params::LearningParams;

/// One f64 that (de)serialises exactly.
struct E(f64);

impl Serialize for E {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&format!("{:?}", self.0))
    }
}

impl<'de> Deserialize<'de> for E {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = E;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a number or a string holding one")
            }
            fn visit_str<Er: de::Error>(self, v: &str) -> Result<E, Er> {
                v.parse::<f64>()
                    .map(E)
                    .map_err(|_| Er::custom(format!("bad number {v:?}")))
            }
            fn visit_f64<Er: de::Error>(self, v: f64) -> Result<E, Er> {
                Ok(E(v))
            }
            fn visit_i64<Er: de::Error>(self, v: i64) -> Result<E, Er> {
                Ok(E(v as f64))
            }
            fn visit_u64<Er: de::Error>(self, v: u64) -> Result<E, Er> {
                Ok(E(v as f64))
            }
        }
        d.deserialize_any(V)
    }
}

/// `#[serde(with = "exact::one")]` for an `f64`.
pub(super) mod one {
    use super::*;
    pub(crate) fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        E(*x).serialize(s)
    }
    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(E::deserialize(d)?.0)
    }
}

/// `#[serde(with = "exact::vec")]` for a `Vec<f64>`.
pub(super) mod vec {
    use super::*;
    pub(crate) fn serialize<S: Serializer>(x: &[f64], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(x.iter().map(|v| E(*v)))
    }
    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Ok(Vec::<E>::deserialize(d)?.into_iter().map(|e| e.0).collect())
    }
}

/// `#[serde(with = "exact::mat")]` for a `Vec<Vec<f64>>`.
pub(super) mod mat {
    use super::*;
    pub(crate) fn serialize<S: Serializer>(x: &[Vec<f64>], s: S) -> Result<S::Ok, S::Error> {
        let rows: Vec<Vec<E>> = x
            .iter()
            .map(|r| r.iter().map(|v| E(*v)).collect())
            .collect();
        rows.serialize(s)
    }
    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Vec<f64>>, D::Error> {
        Ok(Vec::<Vec<E>>::deserialize(d)?
            .into_iter()
            .map(|r| r.into_iter().map(|e| e.0).collect())
            .collect())
    }
}

/// `#[serde(with = "exact::deque")]` for a `VecDeque<f64>`.
pub(super) mod deque {
    use super::*;
    pub(crate) fn serialize<S: Serializer>(x: &VecDeque<f64>, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(x.iter().map(|v| E(*v)))
    }
    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<VecDeque<f64>, D::Error> {
        Ok(Vec::<E>::deserialize(d)?.into_iter().map(|e| e.0).collect())
    }
}

/// `#[serde(with = "exact::params")]` for [`LearningParams`], stored as TOML text.
pub(super) mod params {
    use super::*;
    pub(crate) fn serialize<S: Serializer>(p: &LearningParams, s: S) -> Result<S::Ok, S::Error> {
        let text = toml::to_string(p).map_err(serde::ser::Error::custom)?;
        s.serialize_str(&text)
    }
    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<LearningParams, D::Error> {
        let text = String::deserialize(d)?;
        toml::from_str(&text).map_err(de::Error::custom)
    }
}
