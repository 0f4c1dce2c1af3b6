//! The names of the choices a scenario makes (control laws, path shape, link, pacing), as
//! scenario files and the command line write them: one table per type, read by both.
//!
//! The types are the controller's, the wire's and `rcm-host`'s own; no copy of them is
//! made here for files or arguments. Files (de)serialise them with
//! `#[serde(with = "by_name")]`; the command line parses them with a parser built from
//! [`Named::NAMES`] (in `main.rs`).

use controller_core::{Method, PathShape};
use protocol::Mode;
use rcm_host::session::LinkKind;

/// A choice with a name.
pub trait Named: Copy + PartialEq + Sized + 'static {
    /// Every value, its name, and a line of help, in the order the help lists them.
    const NAMES: &'static [(Self, &'static str, &'static str)];

    /// The value's name.
    #[must_use]
    fn name(self) -> &'static str {
        Self::NAMES.iter().find(|(v, ..)| *v == self).map_or("", |(_, name, _)| name)
    }

    /// The value with `name`, if any.
    #[must_use]
    fn from_name(name: &str) -> Option<Self> {
        Self::NAMES.iter().find(|(_, n, _)| *n == name).map(|(v, ..)| *v)
    }

    /// What a bad name is told: serde's words for an unknown variant.
    #[must_use]
    fn unknown(name: &str) -> String {
        let quoted: Vec<String> = Self::NAMES.iter().map(|(_, n, _)| format!("`{n}`")).collect();
        let expected = match quoted.as_slice() {
            [one] => one.clone(),
            [a, b] => format!("{a} or {b}"),
            all => format!("one of {}", all.join(", ")),
        };
        format!("unknown variant `{name}`, expected {expected}")
    }
}

impl Named for Method {
    const NAMES: &'static [(Self, &'static str, &'static str)] = &[
        (Self::Paper, "paper", "The paper's laws with the errata fixed"),
        (Self::Precise, "precise", "Ours: exact pose increments (default)"),
    ];
}

impl Named for PathShape {
    const NAMES: &'static [(Self, &'static str, &'static str)] = &[
        (Self::Polyline, "polyline", "Straight segments between the points"),
        (Self::Smooth, "smooth", "A centripetal Catmull-Rom curve through the points (default)"),
    ];
}

impl Named for LinkKind {
    const NAMES: &'static [(Self, &'static str, &'static str)] = &[
        (Self::Direct, Self::Direct.name(), "In-process controller, no firmware"),
        (Self::Serial, Self::Serial.name(), "The firmware over a virtual serial link (CRC-32 + COBS frames)"),
        (Self::Can, Self::Can.name(), "The firmware over a virtual classic CAN bus"),
        (Self::CanFd, Self::CanFd.name(), "The firmware over a virtual CAN FD bus"),
    ];
}

impl Named for Mode {
    const NAMES: &'static [(Self, &'static str, &'static str)] = &[
        (Self::Lockstep, "lockstep", "One twist for each pose, computed when it arrives"),
        (Self::FreeRunning, "free-running", "The device's control timer; the host in real time"),
    ];
}

/// `#[serde(with = "by_name")]`: a [`Named`] value as its name.
pub mod by_name {
    use serde::{Deserialize, Deserializer, Serializer};

    use super::Named;

    /// Writes the name.
    ///
    /// # Errors
    /// The serializer's.
    pub fn serialize<T: Named, S: Serializer>(value: &T, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(value.name())
    }

    /// Reads a name.
    ///
    /// # Errors
    /// Not a string, or no value's name.
    pub fn deserialize<'de, T: Named, D: Deserializer<'de>>(deserializer: D) -> Result<T, D::Error> {
        let name = String::deserialize(deserializer)?;
        T::from_name(&name).ok_or_else(|| serde::de::Error::custom(T::unknown(&name)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip<T: Named + std::fmt::Debug>() {
        for (v, name, _) in T::NAMES {
            assert_eq!(T::from_name(name), Some(*v));
            assert_eq!(v.name(), *name);
        }
        assert_eq!(T::from_name("nonsense"), None);
    }

    #[test]
    fn every_name_is_its_value() {
        round_trip::<Method>();
        round_trip::<PathShape>();
        round_trip::<LinkKind>();
        round_trip::<Mode>();
        assert_eq!(Method::unknown("fast"), "unknown variant `fast`, expected `paper` or `precise`");
        assert_eq!(
            LinkKind::unknown("usb"),
            "unknown variant `usb`, expected one of `direct`, `serial`, `can`, `canfd`"
        );
    }
}
