//! The ROS 2 environment variables a lab sets for its graph, read the way ROS 2 reads them.
//!
//! - `ROS_DOMAIN_ID`: the DDS domain, 0 when unset or empty. ROS 2 accepts 0..=232 on Linux
//!   (above 232 the RTPS port numbers leave the 16-bit range); anything else is refused with a
//!   typed error rather than silently joining another domain.
//! - `ROS_AUTOMATIC_DISCOVERY_RANGE` (Jazzy and later): `SUBNET` (the default) or
//!   `SYSTEM_DEFAULT` use every interface; `LOCALHOST` keeps discovery and data on the loopback
//!   interface (127.0.0.1); `OFF` is refused (clf-rig has no static-peer list to fall back on).
//! - `ROS_LOCALHOST_ONLY=1` (Humble and Iron; deprecated in Jazzy): the same as `LOCALHOST`.
//!   When both are set, `ROS_AUTOMATIC_DISCOVERY_RANGE` wins, as in Jazzy.

use crate::error::Ros2Error;

/// Largest domain id ROS 2 accepts on Linux.
pub const MAX_DOMAIN_ID: u16 = 232;

/// Which interfaces the DDS participant uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DiscoveryRange {
    /// Every interface (the ROS 2 default).
    #[default]
    Subnet,
    /// The loopback interface only: nothing leaves this machine.
    Localhost,
}

/// The DDS settings of the ROS 2 environment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RosEnv {
    pub domain_id: u16,
    pub range: DiscoveryRange,
}

impl RosEnv {
    /// Read `ROS_DOMAIN_ID`, `ROS_AUTOMATIC_DISCOVERY_RANGE` and `ROS_LOCALHOST_ONLY`.
    pub fn from_env() -> Result<Self, Ros2Error> {
        let var = |name: &str| std::env::var(name).ok();
        Self::from_vars(
            var("ROS_DOMAIN_ID").as_deref(),
            var("ROS_AUTOMATIC_DISCOVERY_RANGE").as_deref(),
            var("ROS_LOCALHOST_ONLY").as_deref(),
        )
    }

    /// The same rules on given values (`None` = unset).
    pub fn from_vars(
        domain_id: Option<&str>,
        discovery_range: Option<&str>,
        localhost_only: Option<&str>,
    ) -> Result<Self, Ros2Error> {
        let domain_id = match domain_id.map(str::trim) {
            None | Some("") => 0,
            Some(v) => match v.parse::<u16>() {
                Ok(d) if d <= MAX_DOMAIN_ID => d,
                _ => {
                    return Err(Ros2Error::DomainId {
                        value: v.to_string(),
                    });
                }
            },
        };
        let range = match discovery_range.map(str::trim) {
            None | Some("") => match localhost_only.map(str::trim) {
                Some("1") => DiscoveryRange::Localhost,
                None | Some("" | "0") => DiscoveryRange::Subnet,
                Some(v) => {
                    return Err(Ros2Error::EnvValue {
                        name: "ROS_LOCALHOST_ONLY",
                        value: v.to_string(),
                        expected: "0 or 1",
                    });
                }
            },
            Some("SUBNET" | "SYSTEM_DEFAULT") => DiscoveryRange::Subnet,
            Some("LOCALHOST") => DiscoveryRange::Localhost,
            Some(v) => {
                return Err(Ros2Error::EnvValue {
                    name: "ROS_AUTOMATIC_DISCOVERY_RANGE",
                    value: v.to_string(),
                    expected: "SUBNET, LOCALHOST or SYSTEM_DEFAULT (OFF needs static peers, which clf-rig does not configure)",
                });
            }
        };
        Ok(Self { domain_id, range })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_values() {
        assert_eq!(
            RosEnv::from_vars(None, None, None).unwrap(),
            RosEnv::default()
        );
        let e = RosEnv::from_vars(Some(" 42 "), Some("LOCALHOST"), None).unwrap();
        assert_eq!((e.domain_id, e.range), (42, DiscoveryRange::Localhost));
        let e = RosEnv::from_vars(Some(""), None, Some("1")).unwrap();
        assert_eq!((e.domain_id, e.range), (0, DiscoveryRange::Localhost));
        // Jazzy: the range variable overrides the deprecated one.
        let e = RosEnv::from_vars(None, Some("SUBNET"), Some("1")).unwrap();
        assert_eq!(e.range, DiscoveryRange::Subnet);
        assert_eq!(
            RosEnv::from_vars(Some("232"), None, None)
                .unwrap()
                .domain_id,
            232
        );
    }

    #[test]
    fn bad_values_are_typed_errors() {
        for bad in ["233", "-1", "seven", "1.5"] {
            let err = RosEnv::from_vars(Some(bad), None, None).unwrap_err();
            assert!(matches!(err, Ros2Error::DomainId { .. }), "{bad}: {err}");
            assert!(err.to_string().contains(bad));
        }
        let err = RosEnv::from_vars(None, Some("OFF"), None).unwrap_err();
        assert!(
            matches!(
                err,
                Ros2Error::EnvValue {
                    name: "ROS_AUTOMATIC_DISCOVERY_RANGE",
                    ..
                }
            ),
            "{err}"
        );
        let err = RosEnv::from_vars(None, None, Some("yes")).unwrap_err();
        assert!(
            matches!(
                err,
                Ros2Error::EnvValue {
                    name: "ROS_LOCALHOST_ONLY",
                    ..
                }
            ),
            "{err}"
        );
    }
}
