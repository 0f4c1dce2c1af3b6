//! The host's link key and its end of the authenticated link.
//!
//! Where the key comes from, first found wins:
//! 1. `--key-file FILE` (`run`, `hil`): the key as 64 hexadecimal characters;
//! 2. the environment variable `RCM_LINK_KEY`, the same 64 characters;
//! 3. a fresh random key for this run, when host-sim provisions the device itself (the
//!    in-process firmware, or QEMU, whose key page host-sim writes at start). A board on
//!    a serial port has its own key: there it is an error to give none.
//!
//! There is no built-in key anywhere.

use std::path::{Path, PathBuf};

use protocol::{AuthError, Authenticator, DeviceFrame, DeviceMessage, HostFrame, HostMessage, LinkKey, NackReason};

/// The environment variable a key may come from.
pub const KEY_ENV: &str = "RCM_LINK_KEY";

/// Why no key could be had from where it was said to be.
#[derive(Debug, thiserror::Error)]
pub enum GivenKeyError {
    /// The key file cannot be read.
    #[error("--key-file {}: {source}", path.display())]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The key file does not hold a key.
    #[error("--key-file {}: {reason}", path.display())]
    NotAKeyFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: protocol::KeyError,
    },
    /// [`KEY_ENV`] does not hold a key.
    #[error("{KEY_ENV}: {0}")]
    NotAKeyVariable(protocol::KeyError),
}

/// Reads a key file (64 hexadecimal characters).
///
/// # Errors
/// The file cannot be read, or is not a key; the message names the file.
pub fn read_key_file(path: &Path) -> Result<LinkKey, GivenKeyError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| GivenKeyError::Unreadable { path: path.to_path_buf(), source })?;
    LinkKey::from_hex(&text).map_err(|reason| GivenKeyError::NotAKeyFile { path: path.to_path_buf(), reason })
}

/// The key from `--key-file` or [`KEY_ENV`], if either is given.
///
/// # Errors
/// A file or variable that does not hold a key.
pub fn given_key(key_file: Option<&Path>) -> Result<Option<LinkKey>, GivenKeyError> {
    if let Some(path) = key_file {
        return read_key_file(path).map(Some);
    }
    match std::env::var(KEY_ENV) {
        Ok(text) => LinkKey::from_hex(&text).map(Some).map_err(GivenKeyError::NotAKeyVariable),
        Err(_) => Ok(None),
    }
}

/// A fresh random key, from the operating system.
///
/// # Panics
/// If the operating system has no random source (no host this runs on lacks one).
#[must_use]
pub fn random_key() -> LinkKey {
    loop {
        let mut bytes = [0u8; protocol::auth::KEY_LEN];
        getrandom::fill(&mut bytes).unwrap_or_else(|e| panic!("the operating system's random source failed: {e}"));
        if let Ok(key) = LinkKey::from_bytes(bytes) {
            return key;
        }
    }
}

/// The key as 64 lowercase hexadecimal characters (a key file's contents).
#[must_use]
pub fn to_hex(key: &LinkKey) -> String {
    key.bytes().iter().map(|b| format!("{b:02x}")).collect()
}

/// The host's end: seals what it sends (a counter that starts at the host's clock, µs
/// since the Unix epoch, so a restarted host is above what it sent before) and opens
/// what it receives. A frame that does not open is dropped and counted: a forged or
/// replayed `Twist` never reaches the session.
#[derive(Debug, Clone)]
pub struct HostAuth {
    auth: Authenticator,
    /// Device frames dropped: a bad tag, no tag, a counter not above the last, or a
    /// plain frame once the device has authenticated itself.
    pub refused: u64,
    /// Device frames opened.
    pub opened: u64,
}

impl HostAuth {
    /// With `key`.
    #[must_use]
    pub fn new(key: LinkKey) -> Self {
        let now_us = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(1, |d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX / 2));
        Self { auth: Authenticator::new(Some(key), now_us), refused: 0, opened: 0 }
    }

    /// Seals a message. `EStop` goes plain: the device takes it in any envelope, and a
    /// plain one cannot be refused for its counter (another holder of the key may have
    /// moved the device's counter past this host's).
    pub fn seal(&mut self, message: &HostMessage) -> HostFrame {
        if *message == HostMessage::EStop {
            return HostFrame::Plain(HostMessage::EStop);
        }
        self.auth.seal_host(*message)
    }

    /// Opens a device frame. A plain frame from a device with no key is let through
    /// only where it says so (`Ready`, `Nack(NoKey)`), and only until a frame from the
    /// device has authenticated: after that, a plain one is an impostor's.
    pub fn open(&mut self, frame: &DeviceFrame) -> Option<DeviceMessage> {
        let opened = match (self.auth.open_device(frame), frame) {
            (Ok(m), _) => Some(m),
            (
                Err(AuthError::Unauthenticated),
                DeviceFrame::Plain(
                    m @ (DeviceMessage::Ready(_) | DeviceMessage::Nack { reason: NackReason::NoKey, .. }),
                ),
            ) if self.opened == 0 => return Some(*m),
            (Err(_), _) => None,
        };
        match opened {
            Some(m) => {
                self.opened += 1;
                // The device's last accepted counter is ahead of ours (another holder of
                // the key spoke): the next request goes above it.
                if let DeviceMessage::Nack { reason: NackReason::Replayed { last_counter }, .. } = m {
                    self.auth.skip_past(last_counter);
                }
                Some(m)
            }
            None => {
                self.refused += 1;
                None
            }
        }
    }
}
