//! The node's endpoints (ROS_INTERFACE.md): every topic with its QoS, and every service server.
//!
//! Each endpoint is made by one helper from its name, its ROS type and its QoS, so a topic's
//! name, type and QoS are written once, in `Endpoints::create`. Names are relative to the
//! node's namespace (`/ns/base`), except `/diagnostics` and `/clock`, which are absolute.

use ros2_client::{
    MessageTypeName, Name, Node, Publisher, QosProfile, Server, ServiceMapping, ServiceTypeName,
    Subscription,
    qos::{Durability, History, Reliability, WhenFull},
};
use serde::Serialize;

use crate::config::{Config, TwinMode};
use crate::model::Sensor;
use crate::ros::msgs::{
    Clock, DiagnosticArray, Estimate, Float64, Float64MultiArray, GetNaturalFrequenciesRequest,
    GetNaturalFrequenciesResponse, JointState, NaturalFrequencies, PointStamped, Sensors,
    SetBoolRequest, SetBoolResponse, SetTorqueRequest, SetTorqueResponse, StepRequest,
    StepResponse, TipDeflection, TriggerRequest, TriggerResponse,
};
use crate::ros::ros_err;
use crate::{Error, Result};

fn qos(reliable: bool, durability: Durability, depth: usize, when_full: WhenFull) -> QosProfile {
    let r = if reliable {
        Reliability::Reliable { when_full }
    } else {
        Reliability::BestEffort
    };
    QosProfile::publisher_default()
        .reliability(r)
        .durability(durability)
        .history(History::KeepLast { depth })
}

/// The QoS of each kind of endpoint.
struct Qos {
    /// The command topics: `command.reliable`, volatile, depth 10.
    command: QosProfile,
    /// The state topics: reliable, volatile, depth 10; a full send window refuses the sample
    /// rather than blocking the loop.
    state: QosProfile,
    /// `/clock`: reliable, volatile, depth 1, refusing when full like the state topics.
    clock: QosProfile,
    /// `natural_frequencies`: reliable, transient-local (latched), depth 1.
    latched: QosProfile,
    /// `/diagnostics`: reliable, volatile, depth 10.
    diagnostics: QosProfile,
    /// Service requests and responses: reliable, volatile, depth 10.
    service: QosProfile,
    /// The topic hardware interface's state topic: reliable (so that both its `SensorDataQoS`
    /// reader, best effort, and reliable readers match), volatile, depth 5 (`SensorDataQoS`'s
    /// depth), refusing when full like the state topics.
    hardware_state: QosProfile,
    /// The real arm's measurements (shadow mode): best effort, so that both reliable and
    /// best-effort publishers match, volatile, depth 50 (a burst of a quarter second at
    /// 200 Hz waits for the loop instead of being lost).
    measured: QosProfile,
}

impl Qos {
    fn of(cfg: &Config) -> Self {
        Self {
            command: qos(
                cfg.command.reliable,
                Durability::Volatile,
                10,
                WhenFull::DEFAULT,
            ),
            state: qos(true, Durability::Volatile, 10, WhenFull::Fail),
            clock: qos(true, Durability::Volatile, 1, WhenFull::Fail),
            hardware_state: qos(true, Durability::Volatile, 5, WhenFull::Fail),
            latched: qos(true, Durability::TransientLocal, 1, WhenFull::DEFAULT),
            diagnostics: qos(true, Durability::Volatile, 10, WhenFull::DEFAULT),
            service: qos(true, Durability::Volatile, 10, WhenFull::DEFAULT),
            measured: qos(false, Durability::Volatile, 50, WhenFull::DEFAULT),
        }
    }
}

/// The node's namespace (`/` or `/a[/b…]`), which resolves the endpoints' names.
struct Namespace<'a>(&'a str);

impl Namespace<'_> {
    /// `path` in the namespace: `/ns/path`.
    fn rel(&self, path: &str) -> Result<Name> {
        let full = if self.0 == "/" {
            format!("/{path}")
        } else {
            format!("{}/{path}", self.0)
        };
        Name::parse(&full).map_err(|e| Error::Ros(format!("name `{full}`: {e}")))
    }

    /// `base` outside the namespace: `/base`.
    fn abs(&self, base: &str) -> Result<Name> {
        Name::new("/", base).map_err(|e| Error::Ros(format!("name `/{base}`: {e}")))
    }
}

/// A ROS message type: package and name (`("std_msgs", "Float64")`).
type RosType = (&'static str, &'static str);

fn subscription<M: 'static>(
    node: &mut Node,
    name: &Name,
    (pkg, ty): RosType,
    qos: &QosProfile,
) -> Result<Subscription<M>> {
    let topic = node
        .create_topic(name, MessageTypeName::new(pkg, ty), qos)
        .map_err(ros_err)?;
    node.create_subscription(&topic, Some(qos.clone()))
        .map_err(ros_err)
}

fn publisher<M: Serialize>(
    node: &mut Node,
    name: &Name,
    (pkg, ty): RosType,
    qos: &QosProfile,
) -> Result<Publisher<M>> {
    let topic = node
        .create_topic(name, MessageTypeName::new(pkg, ty), qos)
        .map_err(ros_err)?;
    node.create_publisher(&topic, Some(qos.clone()))
        .map_err(ros_err)
}

/// A service server `name` of type `ty` (`std_srvs` for Trigger / SetBool, else
/// `sff_twin_msgs`), with the Enhanced mapping `rmw_fastrtps_cpp` clients need.
fn server<Req, Resp>(
    node: &mut Node,
    name: &Name,
    ty: &str,
    qos: &QosProfile,
) -> Result<Server<Req, Resp>>
where
    Req: ros2_client::Message + Clone + 'static,
    Resp: ros2_client::Message + 'static,
{
    let pkg = if matches!(ty, "Trigger" | "SetBool") {
        "std_srvs"
    } else {
        "sff_twin_msgs"
    };
    node.create_server::<Req, Resp>(
        ServiceMapping::Enhanced,
        name,
        &ServiceTypeName::new(pkg, ty),
        qos.clone(),
        qos.clone(),
    )
    .map_err(ros_err)
}

/// Every topic endpoint and service server of the node.
pub(crate) struct Endpoints {
    /// `torque_cmd`.
    pub torque_cmd: Subscription<Float64>,
    /// `effort_controller/commands`.
    pub effort_cmd: Subscription<Float64MultiArray>,
    /// `hub_speed_cmd`.
    pub hub_speed_cmd: Subscription<Float64>,
    /// `topic_hardware.command_topic` (when `topic_hardware.enabled`).
    pub hardware_commands: Option<Subscription<JointState>>,
    /// `topic_hardware.state_topic` (when `topic_hardware.enabled`).
    pub hardware_states: Option<Publisher<JointState>>,
    /// `joint_states`.
    pub joint_states: Publisher<JointState>,
    /// `tip_deflection`.
    pub tip_deflection: Publisher<TipDeflection>,
    /// `tip_position`.
    pub tip_position: Publisher<PointStamped>,
    /// `sensors` (simulate mode).
    pub sensors: Option<Publisher<Sensors>>,
    /// `estimate` (shadow mode).
    pub estimate: Option<Publisher<Estimate>>,
    /// `measured/joint_states` (shadow mode).
    pub measured_joint_states: Option<Subscription<JointState>>,
    /// `measured/sensors` (shadow mode, when the estimator uses the strain gauge or the
    /// accelerometer).
    pub measured_sensors: Option<Subscription<Sensors>>,
    /// `/clock`.
    pub clock: Publisher<Clock>,
    /// `natural_frequencies`.
    pub natural_frequencies: Publisher<NaturalFrequencies>,
    /// `/diagnostics`.
    pub diagnostics: Publisher<DiagnosticArray>,
    /// The service servers.
    pub servers: Servers,
}

/// Every service server of the node.
pub(crate) struct Servers {
    /// `get_natural_frequencies`.
    pub get_natural_frequencies:
        Server<GetNaturalFrequenciesRequest, GetNaturalFrequenciesResponse>,
    /// `set_torque`.
    pub set_torque: Server<SetTorqueRequest, SetTorqueResponse>,
    /// `reset`.
    pub reset: Server<TriggerRequest, TriggerResponse>,
    /// `pause`.
    pub pause: Server<SetBoolRequest, SetBoolResponse>,
    /// `step`.
    pub step: Server<StepRequest, StepResponse>,
}

impl Endpoints {
    /// Creates every endpoint on `node`, in `namespace`, with the QoS `cfg` asks for.
    ///
    /// # Errors
    /// [`Error::Ros`] for a name the middleware refuses or an endpoint it cannot create.
    pub(crate) fn create(node: &mut Node, namespace: &str, cfg: &Config) -> Result<Self> {
        let n = Namespace(namespace);
        let q = Qos::of(cfg);
        let float64 = ("std_msgs", "Float64");
        let joint_state = ("sensor_msgs", "JointState");
        let sensors = ("sff_twin_msgs", "Sensors");
        let shadow = cfg.mode == TwinMode::Shadow;
        let hardware = &cfg.topic_hardware;
        let reads_sensors_topic = cfg
            .shadow
            .sensors
            .iter()
            .any(|s| matches!(s, Sensor::RootMoment | Sensor::TipAcceleration));
        Ok(Self {
            torque_cmd: subscription(node, &n.rel("torque_cmd")?, float64, &q.command)?,
            effort_cmd: subscription(
                node,
                &n.rel("effort_controller/commands")?,
                ("std_msgs", "Float64MultiArray"),
                &q.command,
            )?,
            hub_speed_cmd: subscription(node, &n.rel("hub_speed_cmd")?, float64, &q.command)?,
            hardware_commands: hardware
                .enabled
                .then(|| {
                    subscription(
                        node,
                        &n.rel(&hardware.command_topic)?,
                        joint_state,
                        &q.command,
                    )
                })
                .transpose()?,
            hardware_states: hardware
                .enabled
                .then(|| {
                    publisher(
                        node,
                        &n.rel(&hardware.state_topic)?,
                        joint_state,
                        &q.hardware_state,
                    )
                })
                .transpose()?,
            joint_states: publisher(node, &n.rel("joint_states")?, joint_state, &q.state)?,
            tip_deflection: publisher(
                node,
                &n.rel("tip_deflection")?,
                ("sff_twin_msgs", "TipDeflection"),
                &q.state,
            )?,
            tip_position: publisher(
                node,
                &n.rel("tip_position")?,
                ("geometry_msgs", "PointStamped"),
                &q.state,
            )?,
            sensors: (!shadow)
                .then(|| publisher(node, &n.rel("sensors")?, sensors, &q.state))
                .transpose()?,
            estimate: shadow
                .then(|| {
                    publisher(
                        node,
                        &n.rel("estimate")?,
                        ("sff_twin_msgs", "Estimate"),
                        &q.state,
                    )
                })
                .transpose()?,
            measured_joint_states: shadow
                .then(|| {
                    subscription(
                        node,
                        &n.rel("measured/joint_states")?,
                        joint_state,
                        &q.measured,
                    )
                })
                .transpose()?,
            measured_sensors: (shadow && reads_sensors_topic)
                .then(|| subscription(node, &n.rel("measured/sensors")?, sensors, &q.measured))
                .transpose()?,
            clock: publisher(node, &n.abs("clock")?, ("rosgraph_msgs", "Clock"), &q.clock)?,
            natural_frequencies: publisher(
                node,
                &n.rel("natural_frequencies")?,
                ("sff_twin_msgs", "NaturalFrequencies"),
                &q.latched,
            )?,
            diagnostics: publisher(
                node,
                &n.abs("diagnostics")?,
                ("diagnostic_msgs", "DiagnosticArray"),
                &q.diagnostics,
            )?,
            servers: Servers {
                get_natural_frequencies: server(
                    node,
                    &n.rel("get_natural_frequencies")?,
                    "GetNaturalFrequencies",
                    &q.service,
                )?,
                set_torque: server(node, &n.rel("set_torque")?, "SetTorque", &q.service)?,
                reset: server(node, &n.rel("reset")?, "Trigger", &q.service)?,
                pause: server(node, &n.rel("pause")?, "SetBool", &q.service)?,
                step: server(node, &n.rel("step")?, "Step", &q.service)?,
            },
        })
    }
}
