//! The repository speaks of the product: its tracked text (code, docs,
//! scripts) says what the tool does and why, never how it was developed.
//! History lives in git; measured figures in `docs/performance.md`.

mod common;

use std::process::Command;

/// Phrases that narrate development rather than describe the product,
/// lower case, matched on word boundaries. Built from parts so that this
/// file does not match itself.
fn narration() -> Vec<String> {
    let s = ["sess", "ion"].concat();
    vec![
        s.clone(),
        format!("{s}s"),
        format!("previous {}", "run"),
        format!("previous {s}"),
        format!("previous {}", "table"),
        format!("later {s}"),
        format!("earlier {s}"),
        format!("this {}", "run measures"),
        format!("the {}", "issue"),
    ]
}

/// Whether `line` (lower case) holds `phrase` with no letter or digit
/// on either side.
fn has_phrase(line: &str, phrase: &str) -> bool {
    let word = |c: Option<char>| c.is_some_and(|c| c.is_alphanumeric() || c == '_');
    line.match_indices(phrase).any(|(i, m)| {
        !word(line[..i].chars().next_back()) && !word(line[i + m.len()..].chars().next())
    })
}

/// The word for a tracker entry followed by a number, with or without `#`.
fn cites_an_issue(line: &str) -> bool {
    let tag = ["iss", "ue"].concat();
    line.match_indices(&tag).any(|(i, m)| {
        let before = line[..i].chars().next_back();
        let after = &line[i + m.len()..];
        let rest = after.trim_start_matches([' ', '#']);
        !before.is_some_and(char::is_alphanumeric)
            && rest.len() < after.len()
            && rest.starts_with(|c: char| c.is_ascii_digit())
    })
}

fn offending_lines(text: &str) -> Vec<(usize, String)> {
    let phrases = narration();
    text.lines()
        .enumerate()
        .filter(|(_, l)| {
            let l = l.to_lowercase();
            phrases.iter().any(|p| has_phrase(&l, p)) || cites_an_issue(&l)
        })
        .map(|(n, l)| (n + 1, l.to_string()))
        .collect()
}

#[test]
fn the_matcher_finds_narration_and_spares_the_product() {
    let bad = [
        &["measured in the previous ", "run on this machine"].concat(),
        &["as the ", "issue asks"].concat(),
        "see Issue #12 for the goals",
        &["a later sess", "ion found it"].concat(),
    ];
    for l in bad {
        assert_eq!(offending_lines(l).len(), 1, "{l}");
    }
    let good = [
        "the tissue of issues is not narration",
        "runs one case per process",
        "issues no warning",
        "obsession with detail",
        "a tissue 3 mm thick",
    ];
    for l in good {
        assert!(offending_lines(l).is_empty(), "{l}");
    }
}

#[test]
fn tracked_text_files_carry_no_development_narration() {
    let root = common::root();
    let out = Command::new("git")
        .arg("-C")
        .arg(&root)
        .args(["ls-files", "-z"])
        .output()
        .expect("git must be installed");
    assert!(out.status.success(), "git ls-files failed");
    let files: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .split('\0')
        .filter(|f| !f.is_empty())
        .map(String::from)
        .collect();
    assert!(
        files.iter().any(|f| f == "README.md"),
        "not the repository root"
    );
    let text_kinds = [".rs", ".md", ".py", ".toml", ".sh"];
    let mut found = Vec::new();
    for f in &files {
        // This file holds the matcher's examples of narration.
        let data_dir = ["tests/invalid/", "luts/", "samples/"]
            .iter()
            .any(|d| f.starts_with(d))
            || f == "tests/repository.rs";
        let text = text_kinds.iter().any(|k| f.ends_with(k))
            || f.starts_with("scripts/")
            || f.starts_with(".ci/");
        if data_dir || !text {
            continue;
        }
        let Ok(content) = std::fs::read_to_string(root.join(f)) else {
            continue;
        };
        for (n, l) in offending_lines(&content) {
            found.push(format!("{f}:{n}: {}", l.trim()));
        }
    }
    assert!(
        found.is_empty(),
        "development narration in tracked files (say what the product does; history lives in git):\n{}",
        found.join("\n")
    );
}
