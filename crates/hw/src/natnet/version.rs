//! [`Version`]: the NatNet bitstream version, which selects the wire layout.

use serde::{Deserialize, Serialize};

use super::NatNetError;

/// A NatNet version `major.minor.build.revision`, as the four bytes SERVERINFO carries.
///
/// Only major.minor select a layout. Supported layouts: 3.0 and 3.1 (one layout), 4.0
/// (adds rigid-body marker names to MODELDEF) and 4.1 (adds a byte size after every frame
/// section count and every MODELDEF type, the asset section, and the precision timestamp).
/// The version-dependent fields follow the NatNet SDK 4.1's `PacketClient.cpp`; where its
/// `NatNetClient.py` differs (it reads the precision timestamp for every 4.x) the C++
/// sample wins, because Motive's own NatNetLib is C++.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default, Serialize, Deserialize,
)]
pub struct Version {
    /// Major version.
    pub major: u8,
    /// Minor version.
    pub minor: u8,
    /// Build number.
    pub build: u8,
    /// Revision.
    pub revision: u8,
}

impl Version {
    /// NatNet 3.0.0.0 (Motive 2.x).
    pub const V3_0: Version = Version::new(3, 0, 0, 0);
    /// NatNet 3.1.0.0 (Motive 2.2 and later 2.x).
    pub const V3_1: Version = Version::new(3, 1, 0, 0);
    /// NatNet 4.0.0.0 (Motive 3.0).
    pub const V4_0: Version = Version::new(4, 0, 0, 0);
    /// NatNet 4.1.0.0 (Motive 3.1).
    pub const V4_1: Version = Version::new(4, 1, 0, 0);

    /// A version from its four parts.
    ///
    /// ```
    /// use softctl_hw::natnet::Version;
    /// assert_eq!(Version::new(4, 1, 0, 0).to_string(), "4.1.0.0");
    /// ```
    pub const fn new(major: u8, minor: u8, build: u8, revision: u8) -> Version {
        Version {
            major,
            minor,
            build,
            revision,
        }
    }

    /// The four wire bytes `[major, minor, build, revision]`.
    pub const fn from_bytes(b: [u8; 4]) -> Version {
        Version::new(b[0], b[1], b[2], b[3])
    }

    /// The four wire bytes.
    pub const fn to_bytes(self) -> [u8; 4] {
        [self.major, self.minor, self.build, self.revision]
    }

    /// Whether frames and model definitions of this version can be decoded.
    pub fn is_supported(self) -> bool {
        self.to_natnet().validate().is_ok()
    }

    /// `Ok` for a supported layout, else [`NatNetError::UnsupportedVersion`].
    pub fn check_supported(self) -> Result<(), NatNetError> {
        if self.is_supported() {
            Ok(())
        } else {
            Err(NatNetError::UnsupportedVersion {
                major: self.major,
                minor: self.minor,
            })
        }
    }

    pub(crate) const fn to_natnet(self) -> natnet::Version {
        natnet::Version::new(self.major, self.minor, self.build, self.revision)
    }

    pub(crate) const fn from_natnet(v: natnet::Version) -> Version {
        Version::new(v.major, v.minor, v.build, v.revision)
    }
}

impl std::fmt::Display for Version {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}.{}.{}.{}",
            self.major, self.minor, self.build, self.revision
        )
    }
}
