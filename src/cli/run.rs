//! `sff_twin run`: the command-line arguments of the ROS 2 node, including the standard
//! `--ros-args` block (`-p name:=value`, `--params-file FILE`, `-r __ns:=/x`, `-r __node:=y`),
//! and their conversion to [`RunOptions`].

use std::path::PathBuf;

use crate::config::Config;
use crate::ros::RunOptions;
use crate::{Error, Result};

/// Arguments of the node (`sff_twin run`, also what `sff_twin` alone starts).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct RunArgs {
    /// Node name (default `sff_twin`).
    #[arg(long, value_name = "NAME")]
    pub name: Option<String>,
    /// Node namespace, e.g. `/arm1` (default `/`).
    #[arg(long, value_name = "NS")]
    pub namespace: Option<String>,
    /// DDS domain id, 0..=232 (default: `ROS_DOMAIN_ID`, else 0).
    #[arg(long, env = "ROS_DOMAIN_ID", value_name = "ID")]
    pub domain_id: Option<u16>,
    /// A ROS 2 parameter file (`<node>: ros__parameters: …`); repeatable, applied in order
    /// before the `-p` overrides.
    #[arg(long = "params-file", value_name = "FILE")]
    pub params_files: Vec<PathBuf>,
    /// The standard ROS 2 argument block: `--ros-args [-p n:=v] [--params-file F]
    /// [-r __ns:=/x] [-r __node:=y] [--]`.
    #[arg(
        long = "ros-args",
        num_args = 0..,
        allow_hyphen_values = true,
        value_terminator = "--",
        value_name = "ROS_ARGS"
    )]
    pub ros_args: Option<Vec<String>>,
    /// Record every published topic into this MCAP file (ROS 2 profile, readable by
    /// `ros2 bag` and Foxglove); finished cleanly on SIGINT / SIGTERM. An existing file is
    /// refused unless `--record-overwrite` is given.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Replace the `--record` file if it exists.
    #[arg(long = "record-overwrite", requires = "record")]
    pub record_overwrite: bool,
}

/// The ROS argument block as parsed, before it is merged with the plain options.
#[derive(Debug, Default, PartialEq)]
struct RosArgs {
    params: Vec<String>,
    params_files: Vec<PathBuf>,
    namespace: Option<String>,
    node_name: Option<String>,
}

fn parse_ros_args(args: &[String]) -> Result<RosArgs> {
    let mut out = RosArgs::default();
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        let mut value = |what: &str| {
            it.next()
                .cloned()
                .ok_or_else(|| Error::Usage(format!("--ros-args: `{flag}` needs a value ({what})")))
        };
        match flag.as_str() {
            "-p" | "--param" => out.params.push(value("name:=value")?),
            "--params-file" => out.params_files.push(PathBuf::from(value("file")?)),
            "-r" | "--remap" => {
                let remap = value("from:=to")?;
                match remap.split_once(":=") {
                    Some(("__ns", ns)) => out.namespace = Some(ns.to_string()),
                    Some(("__node" | "__name", n)) => out.node_name = Some(n.to_string()),
                    _ => {
                        return Err(Error::Usage(format!(
                            "--ros-args: unsupported remap `{remap}`: only `__ns:=/namespace` and \
                             `__node:=name` are supported (topic names are fixed by the node's \
                             namespace)"
                        )));
                    }
                }
            }
            other => {
                return Err(Error::Usage(format!(
                    "--ros-args: unsupported argument `{other}`: allowed -p/--param NAME:=VALUE, \
                     --params-file FILE, -r/--remap __ns:=/NS, -r/--remap __node:=NAME"
                )));
            }
        }
    }
    Ok(out)
}

fn check_namespace(ns: &str) -> Result<String> {
    let ok_token = |t: &str| {
        !t.is_empty()
            && t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            && !t.starts_with(|c: char| c.is_ascii_digit())
            && !t.contains("__")
    };
    let body = ns.strip_prefix('/').unwrap_or(ns);
    if body.is_empty() {
        return Ok("/".to_string());
    }
    if body.split('/').all(ok_token) {
        Ok(format!("/{body}"))
    } else {
        Err(Error::Usage(format!(
            "invalid namespace `{ns}`: allowed `/` or `/name[/name…]` with names of letters, \
             digits and single underscores, not starting with a digit"
        )))
    }
}

fn check_node_name(name: &str) -> Result<String> {
    let ok = !name.is_empty()
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !name.starts_with(|c: char| c.is_ascii_digit())
        && !name.contains("__");
    if ok {
        Ok(name.to_string())
    } else {
        Err(Error::Usage(format!(
            "invalid node name `{name}`: allowed letters, digits and single underscores, not \
             starting with a digit"
        )))
    }
}

/// Largest domain id ROS 2 allows on Linux (the RTPS port mapping limit).
pub const MAX_DOMAIN_ID: u16 = 232;

impl RunArgs {
    /// The arguments of `sff_twin` started without a command: all defaults, the domain from
    /// `ROS_DOMAIN_ID` when set.
    ///
    /// # Errors
    /// [`Error::Usage`] when `ROS_DOMAIN_ID` is not a number.
    pub fn from_env() -> Result<Self> {
        let domain_id = match std::env::var("ROS_DOMAIN_ID") {
            Ok(v) if !v.trim().is_empty() => Some(v.trim().parse::<u16>().map_err(|_| {
                Error::Usage(format!(
                    "invalid ROS_DOMAIN_ID: allowed 0..={MAX_DOMAIN_ID}, got `{v}`"
                ))
            })?),
            _ => None,
        };
        Ok(Self {
            domain_id,
            ..Self::default()
        })
    }

    /// Resolves the arguments into [`RunOptions`]: `--ros-args` remaps win over `--name` /
    /// `--namespace`; parameter files apply in order, then `-p` overrides in order (the last
    /// one wins).
    ///
    /// # Errors
    /// [`Error::Usage`] for an unsupported `--ros-args` entry, an invalid node name or
    /// namespace, or a domain id above [`MAX_DOMAIN_ID`]; [`Error::Config`] for a malformed
    /// `name:=value` or a value its parameter does not allow.
    pub fn to_options(&self) -> Result<RunOptions> {
        let ros = parse_ros_args(self.ros_args.as_deref().unwrap_or(&[]))?;
        let node_name = check_node_name(
            ros.node_name
                .as_deref()
                .or(self.name.as_deref())
                .unwrap_or(RunOptions::DEFAULT_NODE_NAME),
        )?;
        let namespace = check_namespace(
            ros.namespace
                .as_deref()
                .or(self.namespace.as_deref())
                .unwrap_or("/"),
        )?;
        let domain_id = self.domain_id.unwrap_or(0);
        if domain_id > MAX_DOMAIN_ID {
            return Err(Error::Usage(format!(
                "invalid domain id: allowed 0..={MAX_DOMAIN_ID}, got {domain_id}"
            )));
        }
        let mut params_files = self.params_files.clone();
        params_files.extend(ros.params_files);
        // Plain `-p` overrides are the global configuration arguments; these are the ones of
        // the `--ros-args` block.
        let overrides = ros.params;
        // Each override is checked (form, name, type, range) here, so a typo fails before any
        // DDS traffic; the relations between values are checked once all are applied.
        let mut probe = Config::default();
        for o in &overrides {
            probe.apply_override(o)?;
        }
        // An existing recording is refused before anything starts.
        if let Some(path) = &self.record {
            crate::ros::record::refuse_existing(path, self.record_overwrite)?;
        }
        Ok(RunOptions {
            node_name,
            namespace,
            domain_id,
            params_files,
            overrides,
            record: self.record.clone(),
            record_overwrite: self.record_overwrite,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        run: RunArgs,
    }

    fn parse(args: &[&str]) -> Result<RunOptions> {
        let mut v = vec!["sff_twin"];
        v.extend_from_slice(args);
        Cli::try_parse_from(v)
            .map_err(|e| Error::Usage(e.to_string()))?
            .run
            .to_options()
    }

    #[test]
    fn defaults() {
        let o = RunArgs::default().to_options().unwrap();
        assert_eq!(o.node_name, "sff_twin");
        assert_eq!(o.namespace, "/");
        assert_eq!(o.domain_id, 0);
        assert!(o.overrides.is_empty());
    }

    #[test]
    fn ros_args_block_is_understood() {
        let o = parse(&[
            "--name",
            "a",
            "--ros-args",
            "-p",
            "payload.mass:=0.7",
            "--params-file",
            "x.yaml",
            "-r",
            "__ns:=/arm1",
            "-r",
            "__node:=twin2",
            "--",
        ])
        .unwrap();
        assert_eq!(o.node_name, "twin2");
        assert_eq!(o.namespace, "/arm1");
        assert_eq!(o.params_files, vec![PathBuf::from("x.yaml")]);
        assert_eq!(o.overrides, vec!["payload.mass:=0.7".to_string()]);
    }

    #[test]
    fn plain_options_and_domain() {
        let o = parse(&["--namespace", "arm2", "--domain-id", "42"]).unwrap();
        assert_eq!(o.namespace, "/arm2");
        assert_eq!(o.domain_id, 42);
        assert!(o.overrides.is_empty());
    }

    #[test]
    fn bad_arguments_are_named() {
        let e = parse(&["--ros-args", "-r", "joint_states:=js"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("joint_states:=js"), "{e}");
        let e = parse(&["--ros-args", "--enclave", "x"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("--enclave"), "{e}");
        let e = parse(&["--domain-id", "300"]).unwrap_err().to_string();
        assert!(e.contains("0..=232") && e.contains("300"), "{e}");
        let e = parse(&["--namespace", "/a//b"]).unwrap_err().to_string();
        assert!(e.contains("/a//b"), "{e}");
        let e = parse(&["--ros-args", "-p", "payload.mass=0.7"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("payload.mass=0.7"), "{e}");
        let e = parse(&["--ros-args", "-p", "payload.mass:=-1"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("payload.mass") && e.contains("-1"), "{e}");
    }

    #[test]
    fn an_existing_recording_is_refused_unless_overwrite_is_given() {
        let dir = std::env::temp_dir().join(format!("sff_twin_run_args_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("kept.mcap");
        std::fs::write(&file, b"an earlier experiment").unwrap();
        let f = file.to_string_lossy().into_owned();
        let e = parse(&["--record", &f]).unwrap_err();
        assert!(matches!(e, Error::Usage(_)), "{e:?}");
        let e = e.to_string();
        assert!(
            e.contains(&f) && e.contains("exists") && e.contains("21 bytes"),
            "{e}"
        );
        assert!(e.contains("--record-overwrite"), "{e}");
        let o = parse(&["--record", &f, "--record-overwrite"]).unwrap();
        assert_eq!(o.record.as_deref(), Some(file.as_path()));
        assert!(o.record_overwrite);
        // Checking does not touch the file.
        assert_eq!(std::fs::read(&file).unwrap(), b"an earlier experiment");
        let fresh = dir.join("new.mcap");
        let o = parse(&["--record", &fresh.to_string_lossy()]).unwrap();
        assert!(!o.record_overwrite && !fresh.exists());
        // `--record-overwrite` alone names no file.
        assert!(parse(&["--record-overwrite"]).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
