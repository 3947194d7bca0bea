//! The refactors must not change what a performance does: every example score played on the
//! built-in rig gives the same `report.json` as the one kept in `tests/tests/golden/` (apart from
//! `wall_s`, the wall-clock time the run took).
//!
//! To accept a deliberate change, run with `SERVOSCORE_BLESS=1` and review the diff.

use servoscore::SourceFile;
use servoscore::perform::{PerformOptions, perform};
use servoscore::rig::Rig;
use servoscore_tests::{example_scores, workspace_root};

#[test]
fn every_example_score_plays_as_before_on_the_builtin_rig() {
    let rig = Rig::builtin();
    let bless = std::env::var_os("SERVOSCORE_BLESS").is_some();
    let golden_dir = workspace_root().join("tests/tests/golden");
    let mut differ = Vec::new();
    for path in example_scores() {
        let name = path.file_stem().unwrap().to_string_lossy().to_string();
        let text = std::fs::read_to_string(&path).unwrap();
        let source = SourceFile::new(path.display().to_string(), text);
        let mut performed = perform(&source, &rig, &PerformOptions::default())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        performed.report.wall_s = 0.0;
        let json = serde_json::to_string_pretty(&performed.report).unwrap() + "\n";
        let golden = golden_dir.join(format!("{name}.report.json"));
        if bless {
            std::fs::write(&golden, &json).unwrap();
            continue;
        }
        let expected = std::fs::read_to_string(&golden).unwrap_or_else(|e| {
            panic!(
                "{}: {e}; run with SERVOSCORE_BLESS=1 to write it",
                golden.display()
            )
        });
        if expected != json {
            let first = expected
                .lines()
                .zip(json.lines())
                .enumerate()
                .find(|(_, (a, b))| a != b)
                .map(|(i, (a, b))| format!("line {}: kept `{a}`, now `{b}`", i + 1))
                .unwrap_or_else(|| "lengths differ".to_string());
            differ.push(format!("{name}: {first}"));
        }
    }
    assert!(differ.is_empty(), "reports changed:\n{}", differ.join("\n"));
}
