//! The ROS 2 parameter file and `-p name:=value` overrides: reading them into a [`Config`]
//! and writing one out.

use std::path::Path;

use serde_norway::Value;

use super::{Config, ConfigError, PARAMS, ParamValue};

impl Config {
    /// The default configuration, overridden by `file` (only what it names) and then by each
    /// `name:=value` in `overrides`, in order; then validated as a whole.
    ///
    /// # Errors
    /// [`crate::Error::Io`] if the file cannot be read; [`crate::Error::Config`] for anything
    /// invalid, naming the parameter, the allowed range and the value.
    pub fn load(file: Option<&Path>, overrides: &[String]) -> crate::Result<Self> {
        let mut cfg = Config::default();
        if let Some(path) = file {
            let text = std::fs::read_to_string(path).map_err(|source| crate::Error::Io {
                path: path.to_path_buf(),
                source,
            })?;
            cfg.apply_yaml(&text, &path.display().to_string())?;
        }
        for o in overrides {
            cfg.apply_override(o)?;
        }
        cfg.validate()?;
        Ok(cfg)
    }

    /// Parses a whole parameter file on top of the defaults.
    ///
    /// # Errors
    /// As [`Config::apply_yaml`] and [`Config::validate`].
    pub fn from_yaml(text: &str, source_name: &str) -> Result<Self, ConfigError> {
        let mut cfg = Config::default();
        cfg.apply_yaml(text, source_name)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Applies every value a ROS 2 parameter file names. Accepted layouts: `NODE:
    /// ros__parameters: {…}` (any node name, `/**` included) or a bare map of parameters;
    /// nested maps are flattened with `.`.
    ///
    /// # Errors
    /// [`ConfigError::Syntax`] for text that is not such a file; the per-value errors of
    /// [`Config::set_value`]. On error `self` is unchanged.
    pub fn apply_yaml(&mut self, text: &str, source_name: &str) -> Result<(), ConfigError> {
        let syntax = |message: String| ConfigError::Syntax {
            source_name: source_name.to_string(),
            message,
        };
        let root: Value = serde_norway::from_str(text).map_err(|e| syntax(e.to_string()))?;
        let params = match &root {
            Value::Null => return Ok(()),
            Value::Mapping(m) => {
                let nodes: Vec<&Value> = m
                    .values()
                    .filter_map(|v| v.as_mapping().and_then(|n| n.get("ros__parameters")))
                    .collect();
                match nodes.as_slice() {
                    [] => &root,
                    [one] => one,
                    _ => {
                        return Err(syntax(
                            "more than one node section with ros__parameters".into(),
                        ));
                    }
                }
            }
            _ => return Err(syntax("expected a map of parameters".into())),
        };
        let mut flat = Vec::new();
        flatten("", params, &mut flat).map_err(syntax)?;
        let mut next = self.clone();
        for (name, value) in flat {
            next.set_value(&name, value)?;
        }
        *self = next;
        Ok(())
    }

    /// Applies one `name:=value` override (the value in YAML syntax, as `ros2 run … -p` takes it).
    ///
    /// # Errors
    /// [`ConfigError::MalformedOverride`], or the errors of [`Config::set_value`]. On error
    /// `self` is unchanged.
    pub fn apply_override(&mut self, text: &str) -> Result<(), ConfigError> {
        let malformed = || ConfigError::MalformedOverride {
            given: text.to_string(),
        };
        let (name, raw) = text.split_once(":=").ok_or_else(malformed)?;
        let name = name.trim();
        if name.is_empty() || raw.trim().is_empty() {
            return Err(malformed());
        }
        let value = parse_scalar(raw.trim()).ok_or_else(malformed)?;
        self.set_value(name, value)
    }

    /// The configuration as a ROS 2 parameter file for node `node_name` (every parameter).
    pub fn to_yaml(&self, node_name: &str) -> String {
        let mut out = format!("{node_name}:\n  ros__parameters:\n");
        let mut section = "";
        for p in PARAMS {
            let (head, leaf) = p.name.split_once('.').unwrap_or(("", p.name));
            if head != section {
                out.push_str(&format!("    {head}:\n"));
                section = head;
            }
            out.push_str(&format!("      {leaf}: {}\n", p.get(self)));
        }
        out
    }
}

/// Flattens nested YAML maps into `(dotted.name, value)` pairs.
pub(super) fn flatten(
    prefix: &str,
    value: &Value,
    out: &mut Vec<(String, ParamValue)>,
) -> Result<(), String> {
    match value {
        Value::Mapping(m) => {
            for (k, v) in m {
                let key = k
                    .as_str()
                    .ok_or_else(|| format!("parameter names must be text, got {k:?}"))?;
                let name = if prefix.is_empty() {
                    key.to_string()
                } else {
                    format!("{prefix}.{key}")
                };
                flatten(&name, v, out)?;
            }
            Ok(())
        }
        scalar => {
            let v = yaml_scalar(scalar).ok_or_else(|| {
                format!("parameter `{prefix}`: expected a single value, got {scalar:?}")
            })?;
            out.push((prefix.to_string(), v));
            Ok(())
        }
    }
}

fn yaml_scalar(v: &Value) -> Option<ParamValue> {
    match v {
        Value::Bool(b) => Some(ParamValue::Bool(*b)),
        Value::Number(n) => n
            .as_i64()
            .map(ParamValue::Integer)
            .or_else(|| n.as_f64().map(ParamValue::Double)),
        Value::String(s) => Some(ParamValue::String(s.clone())),
        _ => None,
    }
}

/// Parses a `-p` value as ROS does: a YAML scalar (`1`, `1.5`, `true`, `.nan`, `text`).
fn parse_scalar(raw: &str) -> Option<ParamValue> {
    match serde_norway::from_str::<Value>(raw).ok()? {
        Value::Null => None,
        v => yaml_scalar(&v),
    }
}
