//! The arm's record from the messages of a bag: `<namespace>/joint_states`
//! (`sensor_msgs/msg/JointState`) gives the motor and hub positions and velocities by joint
//! name, and `effort[0]` (the motor's effort, where the twin publishes the applied torque) as
//! the torque unless a torque topic is named (`std_msgs/msg/Float64`, or
//! `std_msgs/msg/Float64MultiArray` with one element, as ros2_control's effort controller
//! takes it); `<namespace>/tip_deflection` (`sff_twin_msgs/msg/TipDeflection`, or
//! `std_msgs/msg/Float64`) is used where recorded.
//!
//! Each message is decoded as the type its topic is declared with (CDR: a 4-byte
//! encapsulation header, then little- or big-endian CDR); a topic declared with a type that is
//! not read there is refused, naming the type found and those allowed. Times are the
//! messages' header stamps, or the log time for a type without a header (read as a stamp of
//! the same instant reads: a message logged at its stamp is at the stamp's time).

use std::collections::BTreeMap;
use std::path::Path;

use super::RecordingError;
use super::reader::Format;
use super::storage::{self, Message, Topic};
use crate::identify::IdentifyError;
use crate::identify::record::{Output, Record, Series};
use crate::ros::msgs::{Float64, Float64MultiArray, JointState, TipDeflection};

/// Which topics and joints of a bag are the arm's.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ArmTopics {
    /// The arm's namespace (`/` or `/arm1`).
    pub namespace: String,
    /// A torque topic (relative to the namespace unless absolute); `None`: `effort[0]` of
    /// `joint_states`.
    pub torque_topic: Option<String>,
    /// The JointState name of the motor.
    pub motor_joint: String,
    /// The JointState name of the hub.
    pub hub_joint: String,
}

const JOINT_STATE: &str = "sensor_msgs/msg/JointState";
const TIP_DEFLECTION: &str = "sff_twin_msgs/msg/TipDeflection";
const FLOAT64: &str = "std_msgs/msg/Float64";
const FLOAT64_ARRAY: &str = "std_msgs/msg/Float64MultiArray";

/// The absolute name of `topic` in `namespace`.
fn absolute(namespace: &str, topic: &str) -> String {
    if topic.starts_with('/') {
        topic.to_string()
    } else {
        format!("{}/{topic}", namespace.trim_end_matches('/'))
    }
}

/// A log time in s, as a header stamp of the same instant reads (whole seconds plus
/// nanoseconds), so that a message logged at a stamp is at the stamp's time.
fn secs(ns: u64) -> f64 {
    (ns / 1_000_000_000) as f64 + (ns % 1_000_000_000) as f64 * 1e-9
}

/// `pkg/msg/Name` for `pkg/msg/Name` or the short `pkg/Name`.
fn full_type(name: &str) -> String {
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        [pkg, ty] => format!("{pkg}/msg/{ty}"),
        _ => name.to_string(),
    }
}

/// Which of `allowed` the topic is declared as, refusing another type or a serialization
/// other than CDR.
fn declared(file: &Path, topic: &Topic, allowed: &[&'static str]) -> crate::Result<&'static str> {
    let wrong = |declared: String, allowed: String| RecordingError::WrongType {
        file: file.to_path_buf(),
        topic: topic.name.clone(),
        declared,
        allowed,
    };
    if !topic.encoding.eq_ignore_ascii_case("cdr") {
        return Err(wrong(
            format!("{} in `{}` serialization", topic.type_name, topic.encoding),
            "cdr serialization".into(),
        )
        .into());
    }
    let ty = full_type(&topic.type_name);
    allowed.iter().copied().find(|a| *a == ty).ok_or_else(|| {
        let found = if topic.type_name.is_empty() {
            "no message type".to_string()
        } else {
            topic.type_name.clone()
        };
        wrong(found, allowed.join(" or ")).into()
    })
}

/// Decodes one CDR message (4-byte encapsulation header, then little- or big-endian CDR).
fn decode<T: serde::de::DeserializeOwned>(
    data: &[u8],
    topic: &Topic,
    at: &dyn Fn() -> String,
) -> Result<T, IdentifyError> {
    let bad = |what: String| IdentifyError::data(&topic.name, at(), what);
    if data.len() < 4 {
        return Err(bad(format!(
            "message of {} bytes is shorter than its CDR header",
            data.len()
        )));
    }
    let body = &data[4..];
    let result = match data[1] {
        0x01 | 0x03 => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        0x00 | 0x02 => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        other => return Err(bad(format!("unknown CDR encapsulation {other:#04x}"))),
    };
    result
        .map(|(m, _)| m)
        .map_err(|e| bad(format!("not a valid {} message: {e}", topic.type_name)))
}

/// The series read so far.
#[derive(Debug, Default)]
struct Collected {
    motor: (Series, Series),
    hub: (Series, Series),
    torque: Series,
    tip: Series,
    joint_index: Option<(usize, usize)>,
    /// Every topic seen, with its declared type and message count.
    topics: BTreeMap<String, (String, u64)>,
    /// Every time of the record (the bits of its `f64` seconds) with the integer
    /// nanoseconds it was read from.
    stamps: Stamps,
}

impl Collected {
    fn listed(&self) -> String {
        if self.topics.is_empty() {
            return "no messages".into();
        }
        self.topics
            .iter()
            .map(|(name, (ty, n))| format!("{name} [{ty}, {n} messages]"))
            .collect::<Vec<_>>()
            .join(", ")
    }

    fn joint_state(
        &mut self,
        js: &JointState,
        topic: &str,
        options: &ArmTopics,
        at: &dyn Fn(f64) -> String,
    ) -> Result<(), IdentifyError> {
        let t = js.header.stamp.as_secs_f64();
        self.stamps.insert(t.to_bits(), js.header.stamp.as_nanos());
        let (m, h) = match self.joint_index {
            Some(ix) => ix,
            None => {
                let find = |name: &str, parameter: &str| {
                    js.name.iter().position(|n| n == name).ok_or_else(|| {
                        IdentifyError::data(
                            topic,
                            at(t),
                            format!(
                                "no joint named `{name}` (names: {}; -p {parameter}:=NAME \
                                 names the arm's)",
                                js.name.join(", ")
                            ),
                        )
                    })
                };
                let ix = (
                    find(&options.motor_joint, "names.motor_joint")?,
                    find(&options.hub_joint, "names.hub_joint")?,
                );
                self.joint_index = Some(ix);
                ix
            }
        };
        let field = |v: &Vec<f64>, i: usize, what: &str| {
            v.get(i).copied().ok_or_else(|| {
                IdentifyError::data(
                    topic,
                    at(t),
                    format!("{what} has {} entries, joint index {i} needed", v.len()),
                )
            })
        };
        self.motor.0.time.push(t);
        self.motor.0.value.push(field(&js.position, m, "position")?);
        self.hub.0.time.push(t);
        self.hub.0.value.push(field(&js.position, h, "position")?);
        if !js.velocity.is_empty() {
            self.motor.1.time.push(t);
            self.motor.1.value.push(field(&js.velocity, m, "velocity")?);
            self.hub.1.time.push(t);
            self.hub.1.value.push(field(&js.velocity, h, "velocity")?);
        }
        if options.torque_topic.is_none() {
            self.torque.time.push(t);
            self.torque.value.push(field(&js.effort, 0, "effort")?);
        }
        Ok(())
    }
}

/// The times of a record read from a bag: the bits of each time's `f64` seconds, with the
/// integer nanoseconds of the stamp (or log time) it was read from. At a driver's clock
/// (≈ 1.8e9 s) an `f64` of seconds resolves only 0.24 µs; the nanoseconds are exact.
pub type Stamps = BTreeMap<u64, i64>;

/// Reads the arm's record from the bag at `path` (a storage file of `format`, or a rosbag2
/// directory; see the module docs) and validates it. Returns it with the storage files read
/// and the stamps its times were read from.
///
/// # Errors
/// [`crate::Error::Io`] if a file cannot be read; [`crate::Error::Usage`] naming the file, the
/// topic and the time for an unreadable, cut or wrongly typed bag, a missing topic or joint
/// (listing what is there), an undecodable message, NaN or inf, time not strictly increasing,
/// a torque that never moves the arm.
pub fn read_arm(
    path: &Path,
    format: Format,
    options: &ArmTopics,
) -> crate::Result<(Record, Vec<std::path::PathBuf>, Stamps)> {
    let source = path.display().to_string();
    let js_topic = absolute(&options.namespace, "joint_states");
    let tip_topic = absolute(&options.namespace, "tip_deflection");
    let tau_topic = options
        .torque_topic
        .as_deref()
        .map(|t| absolute(&options.namespace, t));
    let at = |t: f64| format!("{source}, t = {t} s");
    let mut c = Collected::default();
    let files = storage::messages(path, format, &mut |m: Message<'_>| {
        let topic = m.topic;
        let entry = c
            .topics
            .entry(topic.name.clone())
            .or_insert_with(|| (topic.type_name.clone(), 0));
        entry.1 += 1;
        let log_t = secs(m.log_time_ns);
        let log_ns = i64::try_from(m.log_time_ns).unwrap_or(i64::MAX);
        let at_log = || at(log_t);
        if tau_topic.as_deref() == Some(topic.name.as_str()) {
            let value = match declared(path, topic, &[FLOAT64, FLOAT64_ARRAY])? {
                FLOAT64 => decode::<Float64>(m.data, topic, &at_log)?.data,
                _ => {
                    let a: Float64MultiArray = decode(m.data, topic, &at_log)?;
                    match a.data.as_slice() {
                        [v] => *v,
                        other => {
                            return Err(IdentifyError::data(
                                &topic.name,
                                at_log(),
                                format!(
                                    "data has {} elements, allowed exactly 1 (the motor torque)",
                                    other.len()
                                ),
                            )
                            .into());
                        }
                    }
                }
            };
            c.stamps.insert(log_t.to_bits(), log_ns);
            c.torque.time.push(log_t);
            c.torque.value.push(value);
        } else if topic.name == js_topic {
            declared(path, topic, &[JOINT_STATE])?;
            let js: JointState = decode(m.data, topic, &at_log)?;
            c.joint_state(&js, &topic.name, options, &at)?;
        } else if topic.name == tip_topic {
            match declared(path, topic, &[TIP_DEFLECTION, FLOAT64])? {
                TIP_DEFLECTION => {
                    let td: TipDeflection = decode(m.data, topic, &at_log)?;
                    let t = td.header.stamp.as_secs_f64();
                    c.stamps.insert(t.to_bits(), td.header.stamp.as_nanos());
                    c.tip.time.push(t);
                    c.tip.value.push(td.deflection);
                }
                _ => {
                    let f: Float64 = decode(m.data, topic, &at_log)?;
                    c.stamps.insert(log_t.to_bits(), log_ns);
                    c.tip.time.push(log_t);
                    c.tip.value.push(f.data);
                }
            }
        }
        Ok(())
    })?;
    if c.motor.0.is_empty() {
        return Err(IdentifyError::data(
            &js_topic,
            source.clone(),
            format!(
                "missing topic (the recording has: {}); --namespace selects the arm",
                c.listed()
            ),
        )
        .into());
    }
    if let Some(t) = &tau_topic
        && c.torque.is_empty()
    {
        return Err(IdentifyError::data(
            t,
            source,
            format!(
                "missing topic (the recording has: {}); --torque-topic names it",
                c.listed()
            ),
        )
        .into());
    }
    let mut outputs = vec![(Output::MotorAngle, c.motor.0), (Output::HubAngle, c.hub.0)];
    if !c.motor.1.is_empty() {
        outputs.push((Output::MotorSpeed, c.motor.1));
        outputs.push((Output::HubSpeed, c.hub.1));
    }
    if !c.tip.is_empty() {
        outputs.push((Output::TipDeflection, c.tip));
    }
    let record = Record {
        torque: c.torque,
        outputs,
    };
    // Name the topic rather than the CSV column in errors.
    let column_topic = |column: &str| match column {
        "torque_Nm" => tau_topic
            .clone()
            .unwrap_or_else(|| format!("{js_topic} effort[0]")),
        "tip_deflection_m" => tip_topic.clone(),
        "t_s" => format!("{js_topic} (stamps)"),
        _ => js_topic.clone(),
    };
    record.validate(&|_, t| at(t)).map_err(|e| match e {
        IdentifyError::Data {
            column,
            at,
            message,
        } => IdentifyError::Data {
            column: format!("{} ({column})", column_topic(&column)),
            at,
            message,
        },
        other => other,
    })?;
    Ok((record, files, c.stamps))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn topic(type_name: &str, encoding: &str) -> Topic {
        Topic {
            name: "/arm1/joint_states".into(),
            type_name: type_name.into(),
            encoding: encoding.into(),
        }
    }

    #[test]
    fn a_topic_is_read_as_its_declared_type_and_refused_as_another() {
        let file = Path::new("run1");
        let js = topic("sensor_msgs/msg/JointState", "cdr");
        assert_eq!(declared(file, &js, &[JOINT_STATE]).unwrap(), JOINT_STATE);
        // The short form of the name is the same type.
        let short = topic("sensor_msgs/JointState", "CDR");
        assert_eq!(declared(file, &short, &[JOINT_STATE]).unwrap(), JOINT_STATE);
        let f = topic("std_msgs/msg/Float64", "cdr");
        assert_eq!(
            declared(file, &f, &[TIP_DEFLECTION, FLOAT64]).unwrap(),
            FLOAT64
        );
        let e = declared(file, &f, &[JOINT_STATE]).unwrap_err().to_string();
        assert_eq!(
            e,
            "run1: topic /arm1/joint_states is declared as `std_msgs/msg/Float64`; allowed: \
             sensor_msgs/msg/JointState"
        );
        let e = declared(file, &topic("", "cdr"), &[JOINT_STATE])
            .unwrap_err()
            .to_string();
        assert!(e.contains("`no message type`"), "{e}");
        let e = declared(file, &topic(JOINT_STATE, "json"), &[JOINT_STATE])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("in `json` serialization") && e.contains("allowed: cdr"),
            "{e}"
        );
    }

    #[test]
    fn a_log_time_reads_as_the_stamp_of_the_same_instant() {
        use crate::ros::msgs::Time;
        for ns in [0_i64, 15_000_000, 1_005_000_000, 1_766_620_800_123_456_789] {
            let t = Time::from_nanos(ns);
            let ns = u64::try_from(ns).unwrap();
            if t.sec < i32::MAX {
                assert_eq!(secs(ns).to_bits(), t.as_secs_f64().to_bits(), "{ns}");
            }
        }
    }
}
