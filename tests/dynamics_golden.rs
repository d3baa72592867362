//! `sff_twin simulate` with the embedded default configuration against stored output: a
//! change that was meant to leave the model alone (a refactoring, a faster kernel) must leave
//! every printed digit alone.
//!
//! The run is the default arm and model, 2 s of a 2 N·m, 50 ms torque pulse at 0.2 s: the CSV
//! (every state, output, energy and modal coordinate at 200 Hz) and the JSON summary (less
//! its wall time). Both are compared byte for byte with `tests/golden/`.
//!
//! Bit-identity holds for one binary on one kind of CPU: the FEM eigen-solve (faer) picks its
//! SIMD kernels at run time, and AVX-512 and AVX2 kernels sum in different orders. The golden
//! files record the CPU features they were made with; on a CPU with other features the test
//! still compares every value, to 1e-9 of its size (or of 1e-3), and says that it could not
//! check the bits.
//!
//! To re-make the files after an intended change of the numbers:
//! `SFF_TWIN_BLESS=1 cargo test --test dynamics_golden`, and say why in the commit.

use std::path::{Path, PathBuf};
use std::process::Command;

const ARGS: [&str; 5] = [
    "simulate",
    "--duration",
    "2",
    "--torque",
    "pulse:2.0:0.05@0.2",
];

fn golden(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/golden")
        .join(name)
}

/// The CPU features that select faer's kernels, as one line.
fn cpu_features() -> String {
    #[cfg(target_arch = "x86_64")]
    {
        let mut f = vec!["x86_64"];
        if std::arch::is_x86_feature_detected!("avx2") {
            f.push("avx2");
        }
        if std::arch::is_x86_feature_detected!("fma") {
            f.push("fma");
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            f.push("avx512f");
        }
        f.join(" ")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::env::consts::ARCH.to_string()
    }
}

/// Runs the simulation and returns its CSV and its JSON summary without `wall_time_s`.
fn run() -> (String, String) {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("dynamics_golden_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("scratch dir");
    let csv = dir.join("out.csv");
    let out = Command::new(env!("CARGO_BIN_EXE_sff_twin"))
        .args(ARGS)
        .arg("--out")
        .arg(&csv)
        .arg("--json")
        .output()
        .expect("run sff_twin simulate");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The summary as printed, less its wall-time line: re-serializing would compare what
    // a JSON parser makes of the digits, not the digits.
    let json: String = String::from_utf8(out.stdout)
        .expect("UTF-8")
        .lines()
        .filter(|l| !l.contains("\"wall_time_s\""))
        .map(|l| format!("{l}\n"))
        .collect();
    let csv = std::fs::read_to_string(&csv).expect("the CSV");
    let _ = std::fs::remove_dir_all(&dir);
    (csv, json)
}

/// Every number of `got` within `tol` of `want`, relative to `|want| + 1e-3`, field by field.
fn assert_close(what: &str, got: &str, want: &str, tol: f64) {
    let fields = |s: &str| -> Vec<String> {
        s.split(|c: char| c == ',' || c == '\n' || c.is_whitespace())
            .filter(|f| !f.is_empty())
            .map(str::to_string)
            .collect()
    };
    let (g, w) = (fields(got), fields(want));
    assert_eq!(g.len(), w.len(), "{what}: field count");
    let mut worst = 0.0_f64;
    for (i, (a, b)) in g.iter().zip(&w).enumerate() {
        let num = |s: &str| s.trim_end_matches(',').parse::<f64>();
        match (num(a), num(b)) {
            (Ok(x), Ok(y)) => {
                // Relative, with a floor for the values that pass through zero.
                let rel = (x - y).abs() / (y.abs() + 1e-3);
                worst = worst.max(rel);
                assert!(rel <= tol, "{what}: field {i}: {x} against {y} ({rel:.2e})");
            }
            _ => assert_eq!(a, b, "{what}: field {i}"),
        }
    }
    eprintln!("{what}: every value within {worst:.2e} of the golden file");
}

#[test]
fn default_simulation_matches_the_golden_files() {
    let (csv, json) = run();
    let features = cpu_features();
    if std::env::var_os("SFF_TWIN_BLESS").is_some() {
        std::fs::create_dir_all(golden("")).expect("tests/golden");
        std::fs::write(golden("simulate_default_pulse.csv"), &csv).expect("write");
        std::fs::write(golden("simulate_default_pulse.json"), &json).expect("write");
        std::fs::write(
            golden("simulate_default_pulse.cpu"),
            format!("{features}\n"),
        )
        .expect("write");
        eprintln!("golden files written for {features}");
        return;
    }
    let want_csv = std::fs::read_to_string(golden("simulate_default_pulse.csv")).expect("csv");
    let want_json = std::fs::read_to_string(golden("simulate_default_pulse.json")).expect("json");
    let made_on = std::fs::read_to_string(golden("simulate_default_pulse.cpu")).expect("cpu");
    // The run must say something: a pulse that moved nothing would match a file of zeros.
    assert!(json.contains("peak_tip_deflection_m"), "{json}");
    if made_on.trim() == features {
        assert!(
            json == want_json,
            "the JSON summary changed:\n{json}\nagainst\n{want_json}"
        );
        if csv != want_csv {
            let line = csv
                .lines()
                .zip(want_csv.lines())
                .position(|(a, b)| a != b)
                .unwrap_or(csv.lines().count().min(want_csv.lines().count()));
            panic!(
                "the CSV changed, first at line {}:\n{}\nagainst\n{}",
                line + 1,
                csv.lines().nth(line).unwrap_or("(none)"),
                want_csv.lines().nth(line).unwrap_or("(none)")
            );
        }
    } else {
        eprintln!(
            "golden files made on a CPU with `{}`, this one has `{features}`: values compared, \
             not bits",
            made_on.trim()
        );
        assert_close("CSV", &csv, &want_csv, 1e-9);
        assert_close("JSON", &json, &want_json, 1e-9);
    }
}
