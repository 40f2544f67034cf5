//! The RIHS01 type hashes (REP-2011) of the messages rigcal exchanges.
//!
//! Contract: [`TypeHashes::jazzy`] holds ROS 2 Jazzy's hashes; a node's
//! `type_hashes` params override any of them (a robot on another
//! distribution whose definitions changed). The hash is the last chunk of
//! every key expression, so a peer with another hash is a different topic
//! to rmw_zenoh; our subscribers listen under any hash and report the
//! mismatch by name.
//!
//! Where the defaults come from: computed per REP-2011 from Jazzy's message
//! definitions by the `rosbags` package's typestore (`Stores.ROS2_JAZZY`,
//! `hash_rihs01`, rosbags 0.11.9); `std_msgs/msg/String` matches the value
//! in rmw_zenoh's design document and `nav_msgs/msg/Odometry` the key of a
//! live rmw_zenoh robot.

use std::collections::BTreeMap;

/// Jazzy's hashes, by `pkg/msg/Name`.
pub const JAZZY: [(&str, &str); 7] = [
    ("nav_msgs/msg/Odometry", "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"),
    ("geometry_msgs/msg/PoseWithCovarianceStamped", "RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e"),
    ("geometry_msgs/msg/PoseStamped", "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"),
    ("sensor_msgs/msg/CameraInfo", "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275"),
    ("tf2_msgs/msg/TFMessage", "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"),
    ("sensor_msgs/msg/Image", "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47"),
    ("sensor_msgs/msg/CompressedImage", "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a"),
];

/// A type hash that is not `RIHS01_` and 64 lowercase hex digits, or a type
/// with no hash.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TypeHashError {
    /// Not `RIHS01_<64 hex>`.
    #[error("type hash {hash:?} of {ty} is not RIHS01_ followed by 64 lowercase hex digits")]
    Malformed {
        /// The type.
        ty: String,
        /// The value given.
        hash: String,
    },
    /// No default and no override.
    #[error("no type hash for {0}: add it to the node's type_hashes")]
    Unknown(String),
}

/// Type hashes by type name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TypeHashes(BTreeMap<String, String>);

impl TypeHashes {
    /// Jazzy's hashes.
    pub fn jazzy() -> Self {
        Self(JAZZY.iter().map(|(t, h)| (t.to_string(), h.to_string())).collect())
    }

    /// Jazzy's, with `overrides` (from a node's `type_hashes`) checked and applied.
    pub fn with_overrides(overrides: &BTreeMap<String, String>) -> Result<Self, TypeHashError> {
        let mut s = Self::jazzy();
        for (ty, hash) in overrides {
            let ok = hash.len() == 71
                && hash.starts_with("RIHS01_")
                && hash[7..].bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b));
            if !ok {
                return Err(TypeHashError::Malformed {
                    ty: ty.clone(),
                    hash: hash.clone(),
                });
            }
            s.0.insert(ty.clone(), hash.clone());
        }
        Ok(s)
    }

    /// The hash of `ty`.
    pub fn get(&self, ty: &str) -> Result<&str, TypeHashError> {
        self.0
            .get(ty)
            .map(String::as_str)
            .ok_or_else(|| TypeHashError::Unknown(ty.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_well_formed_and_overrides_are_checked() {
        let none = BTreeMap::new();
        let h = TypeHashes::with_overrides(&none).unwrap();
        for (t, _) in JAZZY {
            assert_eq!(h.get(t).unwrap().len(), 71);
        }
        let mut bad = BTreeMap::new();
        bad.insert("nav_msgs/msg/Odometry".to_string(), "RIHS01_xyz".to_string());
        assert!(TypeHashes::with_overrides(&bad).is_err());
        let mut good = BTreeMap::new();
        let other = format!("RIHS01_{}", "0".repeat(64));
        good.insert("nav_msgs/msg/Odometry".to_string(), other.clone());
        assert_eq!(TypeHashes::with_overrides(&good).unwrap().get("nav_msgs/msg/Odometry").unwrap(), other);
        assert!(h.get("std_msgs/msg/Bool").is_err());
    }
}
