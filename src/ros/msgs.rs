//! Wire types of the node: serde mirrors of the ROS 2 messages and services it speaks.
//!
//! CDR is positional, so every struct lists its fields in exactly the order and with exactly
//! the types of its `.msg` / `.srv` definition; the names are the ROS field names. The
//! project's own types mirror `msg_defs/sff_twin_msgs` (a test parses those files and checks
//! these structs against them, field by field). An empty request carries the single `u8`
//! member that rosidl generates for it.

use ros2_client::Message;
use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`: a time point as seconds and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds within the second, `0..1_000_000_000`.
    pub nanosec: u32,
}

impl Time {
    /// The time point `nanos` ns after zero (negative times clamp to zero; times past the
    /// `i32` seconds range saturate).
    pub fn from_nanos(nanos: i64) -> Self {
        let nanos = nanos.max(0);
        let sec = (nanos / 1_000_000_000).min(i64::from(i32::MAX));
        Self {
            sec: sec as i32,
            nanosec: (nanos % 1_000_000_000) as u32,
        }
    }

    /// The time point in ns, exact (an `f64` of seconds resolves only 0.24 µs at the present
    /// epoch).
    pub fn as_nanos(&self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }

    /// The time point in s.
    pub fn as_secs_f64(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

/// `std_msgs/msg/Header`: time stamp and coordinate frame of a message.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Header {
    /// Time stamp (here: simulation time).
    pub stamp: Time,
    /// Coordinate frame the data is expressed in.
    pub frame_id: String,
}

/// `std_msgs/msg/Float64`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Float64 {
    /// The value.
    pub data: f64,
}
impl Message for Float64 {}

/// `std_msgs/msg/MultiArrayDimension`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct MultiArrayDimension {
    /// Label of the dimension.
    pub label: String,
    /// Size of the dimension.
    pub size: u32,
    /// Stride of the dimension.
    pub stride: u32,
}

/// `std_msgs/msg/MultiArrayLayout`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct MultiArrayLayout {
    /// The dimensions, outermost first.
    pub dim: Vec<MultiArrayDimension>,
    /// Padding elements at the front of `data`.
    pub data_offset: u32,
}

/// `std_msgs/msg/Float64MultiArray` (what ros2_control's forward command controllers take).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Float64MultiArray {
    /// Layout of `data`.
    pub layout: MultiArrayLayout,
    /// The values.
    pub data: Vec<f64>,
}
impl Message for Float64MultiArray {}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointState {
    /// Stamp (simulation time) and frame.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Joint positions \[rad\].
    pub position: Vec<f64>,
    /// Joint velocities [rad/s].
    pub velocity: Vec<f64>,
    /// Joint efforts [N·m].
    pub effort: Vec<f64>,
}
impl Message for JointState {}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point {
    /// x \[m\].
    pub x: f64,
    /// y \[m\].
    pub y: f64,
    /// z \[m\].
    pub z: f64,
}

/// `geometry_msgs/msg/PointStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PointStamped {
    /// Stamp (simulation time) and frame.
    pub header: Header,
    /// The point \[m\].
    pub point: Point,
}
impl Message for PointStamped {}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct KeyValue {
    /// Key.
    pub key: String,
    /// Value, as text.
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// [`DiagnosticStatus::OK`], `WARN`, `ERROR` or `STALE`.
    pub level: u8,
    /// Name of the component.
    pub name: String,
    /// Human-readable summary.
    pub message: String,
    /// Hardware identifier.
    pub hardware_id: String,
    /// The figures, as key/value text pairs.
    pub values: Vec<KeyValue>,
}

impl DiagnosticStatus {
    /// Level: everything fine.
    pub const OK: u8 = 0;
    /// Level: warning.
    pub const WARN: u8 = 1;
    /// Level: error.
    pub const ERROR: u8 = 2;
    /// Level: stale data.
    pub const STALE: u8 = 3;
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct DiagnosticArray {
    /// Stamp (simulation time).
    pub header: Header,
    /// One status per component.
    pub status: Vec<DiagnosticStatus>,
}
impl Message for DiagnosticArray {}

/// `rosgraph_msgs/msg/Clock`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Clock {
    /// The simulation time.
    pub clock: Time,
}
impl Message for Clock {}

/// `std_srvs/srv/Trigger` request (empty: the one `u8` member rosidl generates).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct TriggerRequest {
    /// Placeholder member of an empty structure.
    pub structure_needs_at_least_one_member: u8,
}
impl Message for TriggerRequest {}

/// `std_srvs/srv/Trigger` response.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct TriggerResponse {
    /// Whether the trigger was carried out.
    pub success: bool,
    /// What happened, or why not.
    pub message: String,
}
impl Message for TriggerResponse {}

/// `std_srvs/srv/SetBool` request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SetBoolRequest {
    /// The value to set.
    pub data: bool,
}
impl Message for SetBoolRequest {}

/// `std_srvs/srv/SetBool` response.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SetBoolResponse {
    /// Whether the value was applied.
    pub success: bool,
    /// What happened, or why not.
    pub message: String,
}
impl Message for SetBoolResponse {}

/// `sff_twin_msgs/msg/TipDeflection` (`msg_defs/sff_twin_msgs/msg/TipDeflection.msg`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TipDeflection {
    /// Stamp: simulation time; frame: the link (hub) frame.
    pub header: Header,
    /// Tip deflection w(L) \[m\], transverse, in the tangential frame.
    pub deflection: f64,
    /// Tip deflection rate dw/dt at s = L [m/s].
    pub deflection_rate: f64,
    /// Tip slope dw/ds at s = L \[rad\].
    pub slope: f64,
    /// Tip position in the base frame \[m\].
    pub position: Point,
    /// The reduced model's modal coordinates.
    pub modal_coordinates: Vec<f64>,
}
impl Message for TipDeflection {}

/// `sff_twin_msgs/msg/NaturalFrequencies` (`msg_defs/sff_twin_msgs/msg/NaturalFrequencies.msg`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct NaturalFrequencies {
    /// Stamp: simulation time.
    pub header: Header,
    /// Hub speed the frequencies belong to [rad/s].
    pub hub_speed: f64,
    /// Boundary code, as in [`GetNaturalFrequenciesRequest`].
    pub boundary: u8,
    /// Whether in-plane centrifugal softening is included.
    pub softening: bool,
    /// `false` when the linearised system diverges at this speed.
    pub stable: bool,
    /// Flexible-mode frequencies \[Hz\], ascending; the rigid-body mode is not listed.
    pub frequencies_hz: Vec<f64>,
}
impl Message for NaturalFrequencies {}

/// `sff_twin_msgs/msg/Sensors` (`msg_defs/sff_twin_msgs/msg/Sensors.msg`): what the
/// simulated sensors report ([`Readings`](crate::model::Readings) as the sensors' model
/// leaves them).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Sensors {
    /// Stamp: simulation time of the sample; frame: the link (hub) frame.
    pub header: Header,
    /// Motor encoder θm \[rad\].
    pub motor_angle: f64,
    /// Hub encoder θ \[rad\].
    pub hub_angle: f64,
    /// Root strain gauge: bending moment `EI w''(0)` [N·m], positive when the tip bends
    /// towards `+w`.
    pub root_moment: f64,
    /// Tip accelerometer along the deformed link at the tip, outwards [m/s²].
    pub tip_acceleration_tangential: f64,
    /// Tip accelerometer normal to the link at the tip, towards `+w` [m/s²].
    pub tip_acceleration_normal: f64,
}
impl Message for Sensors {}

/// `sff_twin_msgs/msg/Estimate` (`msg_defs/sff_twin_msgs/msg/Estimate.msg`): the shadow
/// twin's estimate of the real arm's state with the standard deviations, and the filter's
/// health.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Estimate {
    /// Stamp: the estimate's time in the measurements' time base; frame: the link (hub) frame.
    pub header: Header,
    /// θm \[rad\].
    pub motor_angle: f64,
    /// Its standard deviation.
    pub motor_angle_std: f64,
    /// θ̇m [rad/s].
    pub motor_speed: f64,
    /// Its standard deviation.
    pub motor_speed_std: f64,
    /// θ \[rad\].
    pub hub_angle: f64,
    /// Its standard deviation.
    pub hub_angle_std: f64,
    /// θ̇ [rad/s].
    pub hub_speed: f64,
    /// Its standard deviation.
    pub hub_speed_std: f64,
    /// `k(θm − θ)` [N·m].
    pub spring_torque: f64,
    /// Its standard deviation.
    pub spring_torque_std: f64,
    /// `w(L)` \[m\].
    pub tip_deflection: f64,
    /// Its standard deviation.
    pub tip_deflection_std: f64,
    /// `ẇ(L)` [m/s].
    pub tip_deflection_rate: f64,
    /// Its standard deviation.
    pub tip_deflection_rate_std: f64,
    /// `w'(L)` \[rad\].
    pub tip_slope: f64,
    /// Its standard deviation.
    pub tip_slope_std: f64,
    /// Tip position in the base frame \[m\].
    pub tip_position: Point,
    /// The standard deviation of each coordinate \[m\].
    pub tip_position_std: Point,
    /// The modal coordinates `z`.
    pub modal_coordinates: Vec<f64>,
    /// Their standard deviations.
    pub modal_coordinates_std: Vec<f64>,
    /// NIS of the last update.
    pub nis: f64,
    /// Readings in that update.
    pub nis_degrees_of_freedom: u32,
    /// NIS summed over `shadow.nis_window_s`.
    pub window_nis: f64,
    /// Its 99.9 % χ² bound.
    pub window_nis_bound: f64,
    /// 0 consistent, 1 suspect, 2 mismatch
    /// ([`Agreement::code`](crate::model::estimator::Agreement::code)).
    pub agreement: u8,
}
impl Message for Estimate {}

/// `sff_twin_msgs/srv/GetNaturalFrequencies` request
/// (`msg_defs/sff_twin_msgs/srv/GetNaturalFrequencies.srv`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct GetNaturalFrequenciesRequest {
    /// Hub speed [rad/s]; ignored when `use_current_speed` is true.
    pub hub_speed: f64,
    /// `true`: the commanded speed in speed mode, else the current hub speed.
    pub use_current_speed: bool,
    /// One of the `BOUNDARY_*` codes.
    pub boundary: u8,
    /// One of the `MODEL_*` codes.
    pub centrifugal_model: u8,
    /// Number of flexible modes; 0: the configured default.
    pub num_modes: u32,
}
impl Message for GetNaturalFrequenciesRequest {}

impl GetNaturalFrequenciesRequest {
    /// The paper's SFF: motor free (torque driven).
    pub const BOUNDARY_FREE_MOTOR: u8 = 0;
    /// Motor angle held (stiff speed/position servo).
    pub const BOUNDARY_LOCKED_MOTOR: u8 = 1;
    /// The paper's §4: rotating cantilever with tip mass.
    pub const BOUNDARY_LOCKED_HUB: u8 = 2;
    /// `model.softening` decides.
    pub const MODEL_CONFIGURED: u8 = 0;
    /// The paper's model: centrifugal stiffening only.
    pub const MODEL_STIFFENING: u8 = 1;
    /// With in-plane softening: what the twin's own dynamics follow.
    pub const MODEL_STIFFENING_SOFTENING: u8 = 2;
}

/// `sff_twin_msgs/srv/GetNaturalFrequencies` response.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct GetNaturalFrequenciesResponse {
    /// Whether the request was answered.
    pub success: bool,
    /// The reason when `success` is false.
    pub message: String,
    /// The hub speed actually used [rad/s].
    pub hub_speed: f64,
    /// `false`: the linearised system diverges at this speed.
    pub stable: bool,
    /// Flexible-mode frequencies \[Hz\], ascending, rigid-body mode excluded.
    pub frequencies_hz: Vec<f64>,
    /// The same modes at hub speed 0 \[Hz\].
    pub nonrotating_frequencies_hz: Vec<f64>,
    /// `"stiffening"` or `"stiffening+softening"`.
    pub model: String,
}
impl Message for GetNaturalFrequenciesResponse {}

/// `sff_twin_msgs/srv/SetTorque` request (`msg_defs/sff_twin_msgs/srv/SetTorque.srv`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SetTorqueRequest {
    /// Motor torque [N·m].
    pub torque: f64,
    /// How long to hold it \[s\]; 0 holds it until the next command.
    pub duration: f64,
}
impl Message for SetTorqueRequest {}

/// `sff_twin_msgs/srv/SetTorque` response.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SetTorqueResponse {
    /// Whether the command was accepted.
    pub success: bool,
    /// What was applied, or why not.
    pub message: String,
}
impl Message for SetTorqueResponse {}

/// `sff_twin_msgs/srv/Step` request (`msg_defs/sff_twin_msgs/srv/Step.srv`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct StepRequest {
    /// Number of physics steps to advance.
    pub steps: u32,
}
impl Message for StepRequest {}

/// `sff_twin_msgs/srv/Step` response.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct StepResponse {
    /// Whether the steps were taken.
    pub success: bool,
    /// What happened, or why not.
    pub message: String,
    /// Simulation time after the steps \[s\].
    pub sim_time: f64,
}
impl Message for StepResponse {}

#[cfg(test)]
mod tests {
    //! The structs against the interface package: each `.msg` / `.srv` file of
    //! `msg_defs/sff_twin_msgs` is parsed and its (name, type) list, with nested standard
    //! types expanded, compared with what serde sees when it walks the struct. A field added,
    //! dropped, renamed, retyped or reordered on either side fails here.

    use super::*;
    use serde::ser::{self, Serialize};
    use std::fmt;

    /// Field layout recorded by walking a value with serde: (dotted name, ROS primitive type).
    #[derive(Default)]
    struct Layout {
        path: Vec<&'static str>,
        fields: Vec<(String, String)>,
        in_seq: usize,
        seq_elem: Option<String>,
    }

    #[derive(Debug)]
    struct LayoutError(String);
    impl fmt::Display for LayoutError {
        fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str(&self.0)
        }
    }
    impl std::error::Error for LayoutError {}
    impl ser::Error for LayoutError {
        fn custom<T: fmt::Display>(msg: T) -> Self {
            LayoutError(msg.to_string())
        }
    }

    impl Layout {
        fn leaf(&mut self, ty: &str) -> Result<(), LayoutError> {
            if self.in_seq > 0 {
                self.seq_elem.get_or_insert_with(|| ty.to_string());
            } else {
                self.fields.push((self.path.join("."), ty.to_string()));
            }
            Ok(())
        }
    }

    type R = Result<(), LayoutError>;

    impl ser::Serializer for &mut Layout {
        type Ok = ();
        type Error = LayoutError;
        type SerializeSeq = Self;
        type SerializeTuple = Self;
        type SerializeTupleStruct = Self;
        type SerializeTupleVariant = Self;
        type SerializeMap = Self;
        type SerializeStruct = Self;
        type SerializeStructVariant = Self;
        fn serialize_bool(self, _: bool) -> R {
            self.leaf("bool")
        }
        fn serialize_i8(self, _: i8) -> R {
            self.leaf("int8")
        }
        fn serialize_i16(self, _: i16) -> R {
            self.leaf("int16")
        }
        fn serialize_i32(self, _: i32) -> R {
            self.leaf("int32")
        }
        fn serialize_i64(self, _: i64) -> R {
            self.leaf("int64")
        }
        fn serialize_u8(self, _: u8) -> R {
            self.leaf("uint8")
        }
        fn serialize_u16(self, _: u16) -> R {
            self.leaf("uint16")
        }
        fn serialize_u32(self, _: u32) -> R {
            self.leaf("uint32")
        }
        fn serialize_u64(self, _: u64) -> R {
            self.leaf("uint64")
        }
        fn serialize_f32(self, _: f32) -> R {
            self.leaf("float32")
        }
        fn serialize_f64(self, _: f64) -> R {
            self.leaf("float64")
        }
        fn serialize_char(self, _: char) -> R {
            Err(ser::Error::custom("char has no ROS type"))
        }
        fn serialize_str(self, _: &str) -> R {
            self.leaf("string")
        }
        fn serialize_bytes(self, _: &[u8]) -> R {
            Err(ser::Error::custom("bytes unused"))
        }
        fn serialize_none(self) -> R {
            Err(ser::Error::custom("Option has no ROS type"))
        }
        fn serialize_some<T: ?Sized + Serialize>(self, _: &T) -> R {
            Err(ser::Error::custom("Option has no ROS type"))
        }
        fn serialize_unit(self) -> R {
            Err(ser::Error::custom("unit has no ROS type"))
        }
        fn serialize_unit_struct(self, _: &'static str) -> R {
            Err(ser::Error::custom("unit struct has no ROS type"))
        }
        fn serialize_unit_variant(self, _: &'static str, _: u32, _: &'static str) -> R {
            Err(ser::Error::custom("enum has no ROS type"))
        }
        fn serialize_newtype_struct<T: ?Sized + Serialize>(self, _: &'static str, v: &T) -> R {
            v.serialize(self)
        }
        fn serialize_newtype_variant<T: ?Sized + Serialize>(
            self,
            _: &'static str,
            _: u32,
            _: &'static str,
            _: &T,
        ) -> R {
            Err(ser::Error::custom("enum has no ROS type"))
        }
        fn serialize_seq(self, _: Option<usize>) -> Result<Self, LayoutError> {
            self.in_seq += 1;
            Ok(self)
        }
        fn serialize_tuple(self, _: usize) -> Result<Self, LayoutError> {
            Err(ser::Error::custom("tuple unused"))
        }
        fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Self, LayoutError> {
            Err(ser::Error::custom("tuple struct unused"))
        }
        fn serialize_tuple_variant(
            self,
            _: &'static str,
            _: u32,
            _: &'static str,
            _: usize,
        ) -> Result<Self, LayoutError> {
            Err(ser::Error::custom("enum unused"))
        }
        fn serialize_map(self, _: Option<usize>) -> Result<Self, LayoutError> {
            Err(ser::Error::custom("map unused"))
        }
        fn serialize_struct(self, _: &'static str, _: usize) -> Result<Self, LayoutError> {
            Ok(self)
        }
        fn serialize_struct_variant(
            self,
            _: &'static str,
            _: u32,
            _: &'static str,
            _: usize,
        ) -> Result<Self, LayoutError> {
            Err(ser::Error::custom("enum unused"))
        }
    }

    impl ser::SerializeSeq for &mut Layout {
        type Ok = ();
        type Error = LayoutError;
        fn serialize_element<T: ?Sized + Serialize>(&mut self, v: &T) -> R {
            v.serialize(&mut **self)
        }
        fn end(self) -> R {
            self.in_seq -= 1;
            if self.in_seq == 0 {
                let elem = self
                    .seq_elem
                    .take()
                    .ok_or_else(|| LayoutError("empty sequence: give it one element".into()))?;
                self.fields.push((self.path.join("."), format!("{elem}[]")));
            }
            Ok(())
        }
    }
    impl ser::SerializeStruct for &mut Layout {
        type Ok = ();
        type Error = LayoutError;
        fn serialize_field<T: ?Sized + Serialize>(&mut self, key: &'static str, v: &T) -> R {
            self.path.push(key);
            let r = v.serialize(&mut **self);
            self.path.pop();
            r
        }
        fn end(self) -> R {
            Ok(())
        }
    }
    macro_rules! unused_compound {
        ($($t:ident),*) => {$(
            impl ser::$t for &mut Layout {
                type Ok = ();
                type Error = LayoutError;
                fn end(self) -> R { Err(ser::Error::custom("unused")) }
                unused_compound!(@body $t);
            }
        )*};
        (@body SerializeTuple) => {
            fn serialize_element<T: ?Sized + Serialize>(&mut self, _: &T) -> R { Err(ser::Error::custom("unused")) }
        };
        (@body SerializeTupleStruct) => {
            fn serialize_field<T: ?Sized + Serialize>(&mut self, _: &T) -> R { Err(ser::Error::custom("unused")) }
        };
        (@body SerializeTupleVariant) => {
            fn serialize_field<T: ?Sized + Serialize>(&mut self, _: &T) -> R { Err(ser::Error::custom("unused")) }
        };
        (@body SerializeStructVariant) => {
            fn serialize_field<T: ?Sized + Serialize>(&mut self, _: &'static str, _: &T) -> R { Err(ser::Error::custom("unused")) }
        };
        (@body SerializeMap) => {
            fn serialize_key<T: ?Sized + Serialize>(&mut self, _: &T) -> R { Err(ser::Error::custom("unused")) }
            fn serialize_value<T: ?Sized + Serialize>(&mut self, _: &T) -> R { Err(ser::Error::custom("unused")) }
        };
    }
    unused_compound!(
        SerializeTuple,
        SerializeTupleStruct,
        SerializeTupleVariant,
        SerializeStructVariant,
        SerializeMap
    );

    /// (dotted name, ROS type) per field, in order.
    type Fields = Vec<(String, String)>;

    fn layout_of<T: Serialize>(value: &T) -> Fields {
        let mut l = Layout::default();
        value.serialize(&mut l).expect("layout walk");
        l.fields
    }

    /// Fields of the standard nested types the project's files use.
    fn standard(ty: &str) -> Option<&'static [(&'static str, &'static str)]> {
        match ty {
            "std_msgs/Header" => Some(&[
                ("stamp.sec", "int32"),
                ("stamp.nanosec", "uint32"),
                ("frame_id", "string"),
            ]),
            "geometry_msgs/Point" => Some(&[("x", "float64"), ("y", "float64"), ("z", "float64")]),
            _ => None,
        }
    }

    /// Parses one section of a `.msg`/`.srv` file into (dotted name, primitive type), with
    /// constants skipped and the standard nested types expanded.
    fn parse_section(text: &str) -> Vec<(String, String)> {
        let mut out = Vec::new();
        for line in text.lines() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let mut it = line.split_whitespace();
            let ty = it.next().expect("type");
            let rest: String = it.collect::<Vec<_>>().join(" ");
            if rest.contains('=') || ty.contains('=') {
                continue; // a constant
            }
            let name = rest.trim().to_string();
            match standard(ty) {
                Some(sub) => {
                    for (n, t) in sub {
                        out.push((format!("{name}.{n}"), t.to_string()));
                    }
                }
                None => out.push((name, ty.to_string())),
            }
        }
        out
    }

    fn msg_file(rel: &str) -> String {
        let path = format!(
            "{}/msg_defs/sff_twin_msgs/{rel}",
            env!("CARGO_MANIFEST_DIR")
        );
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
    }

    fn srv_sections(rel: &str) -> (Fields, Fields) {
        let text = msg_file(rel);
        let (req, resp) = text.split_once("\n---").expect("srv separator");
        (parse_section(req), parse_section(resp))
    }

    fn one() -> Vec<f64> {
        vec![0.0]
    }

    #[test]
    fn tip_deflection_matches_its_msg_file() {
        let v = TipDeflection {
            modal_coordinates: one(),
            ..Default::default()
        };
        assert_eq!(
            layout_of(&v),
            parse_section(&msg_file("msg/TipDeflection.msg"))
        );
    }

    #[test]
    fn sensors_matches_its_msg_file() {
        assert_eq!(
            layout_of(&Sensors::default()),
            parse_section(&msg_file("msg/Sensors.msg"))
        );
    }

    #[test]
    fn estimate_matches_its_msg_file() {
        let v = Estimate {
            modal_coordinates: one(),
            modal_coordinates_std: one(),
            ..Default::default()
        };
        assert_eq!(layout_of(&v), parse_section(&msg_file("msg/Estimate.msg")));
    }

    #[test]
    fn natural_frequencies_matches_its_msg_file() {
        let v = NaturalFrequencies {
            frequencies_hz: one(),
            ..Default::default()
        };
        assert_eq!(
            layout_of(&v),
            parse_section(&msg_file("msg/NaturalFrequencies.msg"))
        );
    }

    #[test]
    fn services_match_their_srv_files() {
        let (req, resp) = srv_sections("srv/GetNaturalFrequencies.srv");
        assert_eq!(layout_of(&GetNaturalFrequenciesRequest::default()), req);
        let r = GetNaturalFrequenciesResponse {
            frequencies_hz: one(),
            nonrotating_frequencies_hz: one(),
            ..Default::default()
        };
        assert_eq!(layout_of(&r), resp);

        let (req, resp) = srv_sections("srv/SetTorque.srv");
        assert_eq!(layout_of(&SetTorqueRequest::default()), req);
        assert_eq!(layout_of(&SetTorqueResponse::default()), resp);

        let (req, resp) = srv_sections("srv/Step.srv");
        assert_eq!(layout_of(&StepRequest::default()), req);
        assert_eq!(layout_of(&StepResponse::default()), resp);
    }

    #[test]
    fn service_constants_match_the_srv_file() {
        let text = msg_file("srv/GetNaturalFrequencies.srv");
        let constant = |name: &str| -> u8 {
            let line = text
                .lines()
                .find(|l| l.contains(&format!("{name}=")))
                .unwrap_or_else(|| panic!("{name} missing"));
            let v = line.split('=').nth(1).unwrap().split_whitespace().next();
            v.unwrap().parse().unwrap()
        };
        type Q = GetNaturalFrequenciesRequest;
        assert_eq!(constant("BOUNDARY_FREE_MOTOR"), Q::BOUNDARY_FREE_MOTOR);
        assert_eq!(constant("BOUNDARY_LOCKED_MOTOR"), Q::BOUNDARY_LOCKED_MOTOR);
        assert_eq!(constant("BOUNDARY_LOCKED_HUB"), Q::BOUNDARY_LOCKED_HUB);
        assert_eq!(constant("MODEL_CONFIGURED"), Q::MODEL_CONFIGURED);
        assert_eq!(constant("MODEL_STIFFENING"), Q::MODEL_STIFFENING);
        assert_eq!(
            constant("MODEL_STIFFENING_SOFTENING"),
            Q::MODEL_STIFFENING_SOFTENING
        );
    }

    #[test]
    fn standard_types_have_their_ros_layout() {
        // Layouts from the ROS 2 Kilted common_interfaces / rcl_interfaces definitions.
        let js = JointState {
            name: vec![String::new()],
            position: one(),
            velocity: one(),
            effort: one(),
            ..Default::default()
        };
        let expect = |s: &[(&str, &str)]| -> Vec<(String, String)> {
            s.iter()
                .map(|(a, b)| (a.to_string(), b.to_string()))
                .collect()
        };
        assert_eq!(
            layout_of(&js),
            expect(&[
                ("header.stamp.sec", "int32"),
                ("header.stamp.nanosec", "uint32"),
                ("header.frame_id", "string"),
                ("name", "string[]"),
                ("position", "float64[]"),
                ("velocity", "float64[]"),
                ("effort", "float64[]"),
            ])
        );
        let arr = Float64MultiArray {
            layout: MultiArrayLayout {
                dim: vec![MultiArrayDimension::default()],
                data_offset: 0,
            },
            data: one(),
        };
        // A sequence of structs is recorded by its first leaf; the struct members are
        // checked through the element type's own layout below.
        assert_eq!(
            layout_of(&arr),
            expect(&[
                ("layout.dim", "string[]"),
                ("layout.data_offset", "uint32"),
                ("data", "float64[]"),
            ])
        );
        assert_eq!(
            layout_of(&MultiArrayDimension::default()),
            expect(&[
                ("label", "string"),
                ("size", "uint32"),
                ("stride", "uint32")
            ])
        );
        assert_eq!(
            layout_of(&DiagnosticStatus {
                values: vec![KeyValue::default()],
                ..Default::default()
            }),
            expect(&[
                ("level", "uint8"),
                ("name", "string"),
                ("message", "string"),
                ("hardware_id", "string"),
                ("values", "string[]"),
            ])
        );
        assert_eq!(
            layout_of(&Clock::default()),
            expect(&[("clock.sec", "int32"), ("clock.nanosec", "uint32")])
        );
        assert_eq!(
            layout_of(&TriggerRequest::default()),
            expect(&[("structure_needs_at_least_one_member", "uint8")])
        );
    }

    #[test]
    fn time_from_nanos_splits_seconds() {
        let t = Time::from_nanos(1_500_000_001);
        assert_eq!((t.sec, t.nanosec), (1, 500_000_001));
        assert_eq!(Time::from_nanos(-5), Time::default());
        assert!((t.as_secs_f64() - 1.500_000_001).abs() < 1e-12);
    }
}
