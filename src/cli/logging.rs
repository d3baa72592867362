//! The process logger: `env_logger` (so `RUST_LOG` works as usual), minus one false alarm.
//!
//! ros2-client's node spinner subscribes to `/clock` with the type `builtin_interfaces/Time`
//! (`ros2-client` 0.12, `Node::spinner`), while `/clock` is `rosgraph_msgs/Clock` in ROS 2
//! and the twin publishes that type there. RustDDS sees its own participant define one topic
//! with two types and logs, at every start, an ERROR ("Inconsistent topic update …") that
//! points at nothing the user did and nothing that affects the twin: the spinner's reader
//! matches no publisher of the real type and reads nothing. That one record is dropped here;
//! an inconsistency on any other topic, or between other types, is still logged.

use log::{Level, Log, Metadata, Record};

/// Where RustDDS logs a topic defined with two types.
const TARGET: &str = "rustdds::discovery::discovery_db";
/// The DDS type names of the twin's `/clock` and of ros2-client's subscription to it.
const CLOCK_TYPE: &str = "rosgraph_msgs::msg::dds_::Clock_";
const SPINNER_CLOCK_TYPE: &str = "builtin_interfaces::msg::dds_::Time_";

/// Installs the logger with `default_filter` where `RUST_LOG` is not set. A second call
/// (tests) leaves the first logger in place.
pub fn init(default_filter: &str) {
    let inner =
        env_logger::Builder::from_env(env_logger::Env::default().default_filter_or(default_filter))
            .build();
    let max = inner.filter();
    if log::set_boxed_logger(Box::new(Filtered { inner })).is_ok() {
        log::set_max_level(max);
    }
}

/// `env_logger` without the `/clock` type alarm of the module docs.
struct Filtered {
    inner: env_logger::Logger,
}

impl Log for Filtered {
    fn enabled(&self, metadata: &Metadata<'_>) -> bool {
        self.inner.enabled(metadata)
    }

    fn log(&self, record: &Record<'_>) {
        if !is_clock_type_alarm(record) {
            self.inner.log(record);
        }
    }

    fn flush(&self) {
        self.inner.flush();
    }
}

/// Whether `record` is RustDDS's error about `/clock` being both `rosgraph_msgs/Clock` and
/// ros2-client's `builtin_interfaces/Time`. Formats the message only for that target's errors.
fn is_clock_type_alarm(record: &Record<'_>) -> bool {
    if record.level() != Level::Error || record.target() != TARGET {
        return false;
    }
    let message = record.args().to_string();
    message.starts_with("Inconsistent topic update")
        && message.contains(CLOCK_TYPE)
        && message.contains(SPINNER_CLOCK_TYPE)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn judge(level: Level, target: &str, message: std::fmt::Arguments<'_>) -> bool {
        is_clock_type_alarm(
            &Record::builder()
                .level(level)
                .target(target)
                .args(message)
                .build(),
        )
    }

    /// The message as RustDDS 0.15.1 formats it (`DiscoveryDB::update_topic_data`), in
    /// both orders of definition.
    #[test]
    fn drops_only_the_clock_type_alarm() {
        let guid = "GUID {01127ee26702ed10b16abd20 EntityId::PARTICIPANT}";
        assert!(judge(
            Level::Error,
            TARGET,
            format_args!(
                "Inconsistent topic update from {guid}: type was: \"{CLOCK_TYPE}\" new type: \
                 \"{SPINNER_CLOCK_TYPE}\""
            )
        ));
        assert!(judge(
            Level::Error,
            TARGET,
            format_args!(
                "Inconsistent topic update from {guid}: type was: \"{SPINNER_CLOCK_TYPE}\" new \
                 type: \"{CLOCK_TYPE}\""
            )
        ));
        // A real inconsistency (a peer's other type on a command topic) is kept.
        assert!(!judge(
            Level::Error,
            TARGET,
            format_args!(
                "Inconsistent topic update from {guid}: type was: \
                 \"std_msgs::msg::dds_::Float64_\" new type: \"std_msgs::msg::dds_::String_\""
            )
        ));
        // So is the same text from elsewhere or at another level.
        let text = format!("Inconsistent topic update: \"{CLOCK_TYPE}\" \"{SPINNER_CLOCK_TYPE}\"");
        assert!(!judge(
            Level::Error,
            "rustdds::rtps::reader",
            format_args!("{text}")
        ));
        assert!(!judge(Level::Warn, TARGET, format_args!("{text}")));
    }
}
