//! The three text parsers a user feeds directly — the configuration loader (YAML parameter
//! files), the `-p name:=value` override parser and the torque-profile parser (inline forms and
//! `t,torque` tables) — never panic, whatever the text, and every refusal names what it
//! refuses.
//!
//! Two kinds of input:
//!
//! - property tests (proptest, fixed seed so a run is reproducible): arbitrary strings, and
//!   structured near-valid inputs built from the real parameter table ([`PARAMS`]) and the
//!   profile grammar (src/profile.rs, module docs) with hostile values — NaN, ±inf, `1e400`,
//!   huge integers, wrong types, lists, maps, empty fields, extra separators;
//! - a corpus of interesting inputs kept in `tests/corpus/{config,param,profile}/`, replayed
//!   one file at a time. Each file's first line is `# expect: ok` or `# expect: err TEXT`: the
//!   input must be accepted, or refused with an error message containing `TEXT` (the parameter
//!   or field it names). For `param` and inline `profile` files the input is the second line,
//!   byte for byte; `config` and `.csv` files are whole inputs (the first line is a comment in
//!   both formats). A parser that panics, accepts NaN, or answers "invalid value" without the
//!   name fails here.
//!
//! What "names the field" means, per error kind (src/config/error.rs, `ConfigError`): unknown /
//! wrong-type / out-of-range / read-only name the parameter (a wrong-type or out-of-range one
//! must be a real parameter of the table, and out-of-range carries the allowed range); a
//! malformed override repeats the text given; a syntax error names its source (the file).

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use sff_twin::config::{Config, ConfigError, PARAMS, ParamKind, spec};
use sff_twin::profile::TorqueProfile;

/// The source name the YAML inputs are parsed under; syntax errors must carry it.
const SOURCE: &str = "corpus";

/// Checks that a configuration error names what it refuses (see the module docs).
fn check_config_error(e: &ConfigError, input: &str) -> Result<(), String> {
    let msg = e.to_string();
    let ok = match e {
        ConfigError::UnknownParameter { name } => msg.contains(name.as_str()),
        ConfigError::WrongType { name, given, .. } => {
            spec(name).is_ok() && msg.contains(name.as_str()) && !given.is_empty()
        }
        ConfigError::OutOfRange { name, range, given } => {
            spec(name).is_ok()
                && msg.contains(name.as_str())
                && !range.is_empty()
                && !given.is_empty()
        }
        ConfigError::ReadOnly { name } => spec(name).is_ok() && msg.contains(name.as_str()),
        ConfigError::MalformedOverride { given } => given == input,
        ConfigError::Syntax { source_name, .. } => source_name == SOURCE && msg.starts_with(SOURCE),
        _ => false,
    };
    if ok {
        Ok(())
    } else {
        Err(format!("error does not name its field: {e:?} ({msg})"))
    }
}

/// Loads a YAML parameter text on the defaults; a refusal must name its field. Returns the
/// configuration or the error's text.
fn load_yaml(text: &str) -> Result<Config, String> {
    match Config::from_yaml(text, SOURCE) {
        Ok(cfg) => Ok(cfg),
        Err(e) => {
            check_config_error(&e, text)?;
            Err(e.to_string())
        }
    }
}

/// Applies one override on the defaults and validates; a refusal must name its field.
fn load_override(text: &str) -> Result<Config, String> {
    let mut cfg = Config::default();
    let r = cfg.apply_override(text).and_then(|()| cfg.validate());
    match r {
        Ok(()) => Ok(cfg),
        Err(e) => {
            check_config_error(&e, text)?;
            Err(e.to_string())
        }
    }
}

/// Every value of an accepted configuration passes its own rule (nothing NaN or out of range
/// slipped through).
fn assert_valid(cfg: &Config) {
    for p in PARAMS {
        let v = p.get(cfg);
        assert!(
            p.check(v.clone()).is_ok(),
            "{} = {v} accepted but out of its range",
            p.name
        );
    }
}

/// Parses an inline torque profile; `file:` forms are not fuzzed (they would read arbitrary
/// paths), the table text is fuzzed through [`TorqueProfile::from_csv`] instead.
fn parse_profile(text: &str) -> Result<TorqueProfile, String> {
    assert!(!text.starts_with("file:"), "file profiles are not fuzzed");
    TorqueProfile::parse(text).map_err(|e| {
        let msg = e.to_string();
        assert!(
            msg.starts_with(&format!("torque profile `{text}`")),
            "profile error does not name the input: {msg}"
        );
        msg
    })
}

/// A profile's numbers are all finite, and its torque at a few instants too.
fn assert_finite_profile(p: &TorqueProfile) {
    for t in [0.0, 0.05, 0.5, 1.0, 10.0] {
        let tau = p.torque(t, 2.0);
        assert!(tau.is_finite(), "{p:?} gives τ({t}) = {tau}");
    }
}

/// Text of a hostile or ordinary YAML scalar / collection.
fn yaml_value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|x| format!("{x:e}")),
        (-1.0e3..1.0e3_f64).prop_map(|x| format!("{x}")),
        (0.0..10.0_f64).prop_map(|x| format!("{x}")),
        any::<i64>().prop_map(|i| i.to_string()),
        (0..50_i64).prop_map(|i| i.to_string()),
        Just(".nan".to_string()),
        Just(".inf".to_string()),
        Just("-.inf".to_string()),
        Just("1e400".to_string()),
        Just("123456789012345678901234567890".to_string()),
        Just("~".to_string()),
        Just("true".to_string()),
        Just("\"\"".to_string()),
        Just("[1.0, 2.0]".to_string()),
        Just("{a: 1}".to_string()),
        Just("fast".to_string()),
        Just("best_effort".to_string()),
        "[a-z_/0-9]{0,12}",
        "\"[ -~]{0,12}\"",
    ]
}

/// A parameter name from the table, or a near-miss of one.
fn param_name() -> impl Strategy<Value = String> {
    let real = proptest::sample::select(PARAMS.iter().map(|p| p.name).collect::<Vec<_>>());
    prop_oneof![
        4 => real.clone().prop_map(str::to_string),
        1 => (real.clone(), "[a-z.]{1,3}").prop_map(|(n, s)| format!("{n}{s}")),
        1 => real.prop_map(|n| n.replacen('.', "", 1)),
        1 => "[a-z]{1,8}\\.[a-z_]{1,12}",
    ]
}

fn fuzz_config() -> ProptestConfig {
    ProptestConfig {
        cases: 512,
        rng_seed: RngSeed::Fixed(0x5ff_f022),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(fuzz_config())]

    #[test]
    fn yaml_loader_never_panics_on_arbitrary_text(text in "\\PC{0,200}") {
        match load_yaml(&text) {
            Ok(cfg) => assert_valid(&cfg),
            Err(e) => prop_assert!(!e.starts_with("error does not"), "{e}"),
        }
    }

    #[test]
    fn yaml_loader_never_panics_on_yaml_like_text(
        text in "([a-z_.:\\-\\[\\]{}, \\n&*!|>'\"#0-9]|ros__parameters|sff_twin){0,60}"
    ) {
        match load_yaml(&text) {
            Ok(cfg) => assert_valid(&cfg),
            Err(e) => prop_assert!(!e.starts_with("error does not"), "{e}"),
        }
    }

    #[test]
    fn yaml_values_are_accepted_in_range_or_refused_by_name(
        name in param_name(),
        value in yaml_value(),
        wrapped in any::<bool>(),
    ) {
        let (head, leaf) = name.split_once('.').unwrap_or(("", name.as_str()));
        let body = if head.is_empty() {
            format!("{leaf}: {value}\n")
        } else {
            format!("{head}:\n  {leaf}: {value}\n")
        };
        let text = if wrapped {
            let indented: String = body.lines().map(|l| format!("    {l}\n")).collect();
            format!("sff_twin:\n  ros__parameters:\n{indented}")
        } else {
            body
        };
        match load_yaml(&text) {
            Ok(cfg) => {
                assert_valid(&cfg);
                // Accepted: it was a real parameter, and it holds the value given.
                let p = spec(&name).map_err(|e| TestCaseError::fail(e.to_string()))?;
                let got = p.get(&cfg);
                if p.kind() == ParamKind::Double && let Ok(x) = value.parse::<f64>() {
                    prop_assert_eq!(got, sff_twin::config::ParamValue::Double(x));
                }
            }
            Err(e) => prop_assert!(!e.starts_with("error does not"), "{}", e),
        }
    }

    #[test]
    fn override_parser_never_panics_on_arbitrary_text(text in "\\PC{0,80}") {
        match load_override(&text) {
            Ok(cfg) => assert_valid(&cfg),
            Err(e) => prop_assert!(!e.starts_with("error does not"), "{e}"),
        }
    }

    #[test]
    fn overrides_are_accepted_in_range_or_refused_by_name(
        name in param_name(),
        sep in prop_oneof![4 => Just(":="), 1 => Just("="), 1 => Just(":"), 1 => Just(":=:=")],
        value in yaml_value(),
    ) {
        let text = format!("{name}{sep}{value}");
        match load_override(&text) {
            Ok(cfg) => {
                assert_valid(&cfg);
                prop_assert!(spec(&name).is_ok(), "unknown {name} accepted");
            }
            Err(e) => {
                prop_assert!(!e.starts_with("error does not"), "{}", e);
                prop_assert!(e.contains(name.as_str()) || e.contains(&text),
                    "`{}` refused without its name: {}", text, e);
            }
        }
    }

    #[test]
    fn profile_parser_never_panics_on_arbitrary_text(text in "\\PC{0,60}") {
        prop_assume!(!text.starts_with("file:"));
        if let Ok(p) = parse_profile(&text) {
            assert_finite_profile(&p);
        }
    }

    #[test]
    fn near_valid_profiles_are_parsed_or_refused_by_field(
        kind in prop_oneof![Just("step"), Just("pulse"), Just("sine"), Just("chirp"),
                            Just("steps"), Just("")],
        fields in proptest::collection::vec(
            prop_oneof![
                (-1.0e3..1.0e3_f64).prop_map(|x| x.to_string()),
                any::<f64>().prop_map(|x| format!("{x:e}")),
                Just("NaN".to_string()), Just("inf".to_string()), Just("-inf".to_string()),
                Just("1e400".to_string()), Just(String::new()), Just("x".to_string()),
                Just("0".to_string()), Just("-0".to_string()),
            ],
            0..5,
        ),
        start in proptest::option::of(prop_oneof![
            (0.0..5.0_f64).prop_map(|x| x.to_string()),
            Just("-1".to_string()), Just("NaN".to_string()), Just("@".to_string()),
        ]),
    ) {
        let mut text = format!("{kind}:{}", fields.join(":"));
        if let Some(s) = &start {
            text.push('@');
            text.push_str(s);
        }
        match parse_profile(&text) {
            Ok(p) => assert_finite_profile(&p),
            Err(e) => {
                // Refusals name the field (amplitude, width, frequency, start time), the
                // value count, or the allowed kinds.
                let named = ["AMP", "WIDTH", "FREQ_HZ", "F0", "F1", "T0", "value(s)",
                             "unknown kind", "expected step:AMP"];
                prop_assert!(named.iter().any(|n| e.contains(n)), "{}", e);
            }
        }
    }

    #[test]
    fn torque_tables_never_panic_and_hold_only_finite_increasing_rows(
        rows in proptest::collection::vec(
            prop_oneof![
                4 => (-1.0..10.0_f64, -5.0..5.0_f64).prop_map(|(t, x)| format!("{t},{x}")),
                1 => Just("t,torque".to_string()),
                1 => Just("nan,1".to_string()),
                1 => Just("1,inf".to_string()),
                1 => Just("1,2,3".to_string()),
                1 => Just("# comment".to_string()),
                1 => Just(String::new()),
                1 => "\\PC{0,12}",
            ],
            0..12,
        ),
    ) {
        let text = rows.join("\n");
        match TorqueProfile::from_csv(&text, SOURCE) {
            Ok(p) => {
                let TorqueProfile::Table { times, torques } = &p else {
                    return Err(TestCaseError::fail("a table parses to Table"));
                };
                prop_assert!(!times.is_empty() && times.len() == torques.len());
                prop_assert!(times.windows(2).all(|w| w[1] > w[0]), "{:?}", times);
                prop_assert!(times.iter().chain(torques).all(|v| v.is_finite()));
                assert_finite_profile(&p);
            }
            Err(e) => {
                let msg = e.to_string();
                // Names the source, and a line number when a row is at fault.
                prop_assert!(msg.starts_with(SOURCE), "{}", msg);
            }
        }
    }
}

/// One corpus case: the expectation and the input.
#[derive(Debug)]
struct Case {
    path: PathBuf,
    expect_ok: bool,
    expect_text: String,
    input: String,
}

fn corpus(dir: &str) -> Vec<Case> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/corpus")
        .join(dir);
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&root)
        .unwrap_or_else(|e| panic!("{}: {e}", root.display()))
        .map(|e| e.expect("corpus entry").path())
        .collect();
    paths.sort();
    paths
        .into_iter()
        .map(|path| {
            let bytes = std::fs::read(&path).expect("corpus file");
            let text = String::from_utf8(bytes).expect("corpus files are UTF-8");
            let (head, rest) = text.split_once('\n').unwrap_or((text.as_str(), ""));
            let expect = head
                .strip_prefix("# expect: ")
                .unwrap_or_else(|| panic!("{}: first line must be `# expect: …`", path.display()));
            let (expect_ok, expect_text) = match expect.strip_prefix("err ") {
                Some(t) => (false, t.to_string()),
                None if expect == "ok" => (true, String::new()),
                None => panic!("{}: expect `ok` or `err TEXT`", path.display()),
            };
            Case {
                path,
                expect_ok,
                expect_text,
                input: rest.to_string(),
            }
        })
        .collect()
}

fn check_case(case: &Case, whole: &str, outcome: Result<(), String>) {
    let name = case.path.display();
    match (case.expect_ok, outcome) {
        (true, Ok(())) => {}
        (true, Err(e)) => panic!("{name}: expected acceptance, got: {e}"),
        (false, Ok(())) => panic!(
            "{name}: accepted, expected an error naming `{}`",
            case.expect_text
        ),
        (false, Err(e)) => {
            assert!(
                !e.starts_with("error does not"),
                "{name}: {e}\ninput: {whole:?}"
            );
            assert!(
                e.contains(&case.expect_text),
                "{name}: error does not name `{}`: {e}",
                case.expect_text
            );
        }
    }
}

#[test]
fn config_corpus_replays() {
    let cases = corpus("config");
    assert!(cases.len() >= 20, "config corpus has {} files", cases.len());
    for case in &cases {
        // The whole file is the input: the expectation line is a YAML comment.
        let whole = std::fs::read_to_string(&case.path).expect("corpus file");
        let outcome = load_yaml(&whole).map(|cfg| assert_valid(&cfg));
        check_case(case, &whole, outcome);
    }
}

#[test]
fn param_corpus_replays() {
    let cases = corpus("param");
    assert!(cases.len() >= 20, "param corpus has {} files", cases.len());
    for case in &cases {
        let outcome = load_override(&case.input).map(|cfg| assert_valid(&cfg));
        check_case(case, &case.input, outcome);
    }
}

#[test]
fn profile_corpus_replays() {
    let cases = corpus("profile");
    assert!(
        cases.len() >= 25,
        "profile corpus has {} files",
        cases.len()
    );
    for case in &cases {
        let outcome = if case.path.extension().is_some_and(|e| e == "csv") {
            let whole = std::fs::read_to_string(&case.path).expect("corpus file");
            TorqueProfile::from_csv(&whole, SOURCE)
                .map(|p| assert_finite_profile(&p))
                .map_err(|e| e.to_string())
        } else {
            parse_profile(&case.input).map(|p| assert_finite_profile(&p))
        };
        check_case(case, &case.input, outcome);
    }
}
