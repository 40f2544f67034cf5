//! The RIHS01 type hashes (REP-2011) of the messages rigcal exchanges.
//!
//! Contract: [`TypeHashes::jazzy`] holds ROS 2 Jazzy's hashes; a node's
//! `type_hashes` params override any of them (a robot on another
//! distribution whose definitions changed). The hash is the last chunk of
//! every key expression, so a peer with another hash is a different topic
//! to rmw_zenoh; our subscribers listen under any hash and report the
//! mismatch by name.
//!
//! Where the defaults come from: ROS 2 Jazzy's RIHS01 hashes (REP-2011,
//! computed by `rosidl_generator_type_description` from each package's
//! `.msg` and shipped as `share/<pkg>/msg/<Name>.json`). Each value below
//! was checked three ways: (1) recomputed from Jazzy's definitions with the
//! `rosbags` package's typestore (`get_typestore(Stores.ROS2_JAZZY)
//! .hash_rihs01(name)`, rosbags 0.11.9, the version `.ci/python-venv`
//! pins), which gives exactly these strings; (2) against published tables
//! of Jazzy hashes in public ROS 2 over zenoh clients (e.g. roslibrust's
//! generated Jazzy messages for `PoseStamped` and
//! `PoseWithCovarianceStamped`), and `nav_msgs/msg/Odometry` against the
//! key `0/robot1/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_3cc97dc7...`
//! of a live rmw_zenoh robot; (3) at test time, the interop test's Python
//! peer keys its samples with rosbags' hashes, so a wrong default here
//! fails `tests/tests/ros2_interop.rs`. `std_msgs/msg/String` (not used
//! here) is the value in rmw_zenoh's `docs/design.md` examples, which the
//! names tests use.

use std::collections::BTreeMap;

/// Jazzy's hashes, by `pkg/msg/Name` (sources: the module docs).
pub const JAZZY: [(&str, &str); 7] = [
    // rosbags ROS2_JAZZY; the key of a live rmw_zenoh robot's /odom.
    (
        "nav_msgs/msg/Odometry",
        "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    ),
    // rosbags ROS2_JAZZY; roslibrust's generated Jazzy geometry_msgs.
    (
        "geometry_msgs/msg/PoseWithCovarianceStamped",
        "RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e",
    ),
    // rosbags ROS2_JAZZY; roslibrust's generated Jazzy geometry_msgs.
    (
        "geometry_msgs/msg/PoseStamped",
        "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    ),
    // rosbags ROS2_JAZZY; tables of Jazzy hashes in public rmw_zenoh clients.
    (
        "sensor_msgs/msg/CameraInfo",
        "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275",
    ),
    // rosbags ROS2_JAZZY; tables of Jazzy hashes in public rmw_zenoh clients.
    (
        "tf2_msgs/msg/TFMessage",
        "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
    ),
    // rosbags ROS2_JAZZY; tables of Jazzy hashes in public rmw_zenoh clients.
    (
        "sensor_msgs/msg/Image",
        "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
    ),
    // rosbags ROS2_JAZZY; tables of Jazzy hashes in public rmw_zenoh clients.
    (
        "sensor_msgs/msg/CompressedImage",
        "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a",
    ),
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
        Self(
            JAZZY
                .iter()
                .map(|(t, h)| (t.to_string(), h.to_string()))
                .collect(),
        )
    }

    /// Jazzy's, with `overrides` (from a node's `type_hashes`) checked and applied.
    pub fn with_overrides(overrides: &BTreeMap<String, String>) -> Result<Self, TypeHashError> {
        let mut s = Self::jazzy();
        for (ty, hash) in overrides {
            let ok = hash.len() == 71
                && hash.starts_with("RIHS01_")
                && hash[7..]
                    .bytes()
                    .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b));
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
        bad.insert(
            "nav_msgs/msg/Odometry".to_string(),
            "RIHS01_xyz".to_string(),
        );
        assert!(TypeHashes::with_overrides(&bad).is_err());
        let mut good = BTreeMap::new();
        let other = format!("RIHS01_{}", "0".repeat(64));
        good.insert("nav_msgs/msg/Odometry".to_string(), other.clone());
        assert_eq!(
            TypeHashes::with_overrides(&good)
                .unwrap()
                .get("nav_msgs/msg/Odometry")
                .unwrap(),
            other
        );
        assert!(h.get("std_msgs/msg/Bool").is_err());
    }
}
