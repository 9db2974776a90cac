//! The layout of the root package (docs/ARCHITECTURE.md): `runtime` imports no task, no module
//! imports "upwards" (tools and tasks never import the CLI, a task never imports a task built
//! on it), `main.rs` stays a thin entry point and no file in `src/` grows past 1000 lines.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// The unit a file belongs to: `runtime`, `cli`, `tools`, `tasks::<task>` (or `root`).
fn unit_of(file: &Path) -> String {
    let rel = file.strip_prefix(src()).unwrap();
    let parts: Vec<String> = rel
        .iter()
        .map(|c| c.to_string_lossy().trim_end_matches(".rs").to_string())
        .collect();
    match parts.first().map(String::as_str) {
        Some("tasks") if parts.len() > 2 => format!("tasks::{}", parts[1]),
        Some(p) if parts.len() > 1 => p.to_string(),
        _ => "root".into(),
    }
}

/// The units a file refers to through `crate::...` paths (in `use` lines and in code).
fn references(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for (i, _) in text.match_indices("crate::") {
        let rest = &text[i + "crate::".len()..];
        let seg: Vec<&str> = rest
            .split(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':'))
            .next()
            .unwrap_or("")
            .split("::")
            .collect();
        match seg.as_slice() {
            ["tasks", task, ..] if !task.is_empty() => {
                out.insert(format!("tasks::{task}"));
            }
            [first, ..] if !first.is_empty() => {
                out.insert(first.to_string());
            }
            _ => {}
        }
    }
    out
}

fn graph() -> BTreeMap<String, BTreeSet<String>> {
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in files {
        let unit = unit_of(&f);
        let text = std::fs::read_to_string(&f).unwrap();
        let refs = references(&text);
        let e = g.entry(unit.clone()).or_default();
        e.extend(refs.into_iter().filter(|r| *r != unit));
    }
    g
}

#[test]
fn runtime_imports_no_task_and_nothing_imports_upwards() {
    let g = graph();
    assert!(
        g.contains_key("runtime") && g.contains_key("tasks::pre_align"),
        "{g:?}"
    );
    // What each unit may use (besides itself and the library crates).
    let allowed: BTreeMap<&str, &[&str]> = [
        ("runtime", &[][..]),
        ("cell", &["runtime"][..]),
        ("servo", &["runtime"][..]),
        ("tools", &["runtime"][..]),
        ("tasks::pre_align", &["runtime"][..]),
        ("tasks::full_task", &["runtime", "tasks::pre_align"][..]),
        ("tasks::peg_in_hole", &["runtime"][..]),
        (
            "cli",
            &[
                "runtime",
                "cell",
                "servo",
                "tools",
                "tasks::pre_align",
                "tasks::full_task",
                "tasks::peg_in_hole",
            ][..],
        ),
        ("tasks", &["runtime"][..]),
        (
            "root",
            &["cell", "cli", "runtime", "servo", "tasks", "tools"][..],
        ),
    ]
    .into_iter()
    .collect();
    for (unit, uses) in &g {
        let ok = allowed
            .get(unit.as_str())
            .unwrap_or_else(|| panic!("unit {unit} is not in the layout of docs/ARCHITECTURE.md"));
        for u in uses {
            assert!(
                ok.contains(&u.as_str()),
                "{unit} uses {u}: not allowed by the layout"
            );
        }
    }
}

#[test]
fn the_unit_graph_has_no_cycle() {
    let g = graph();
    // Depth-first search with colours.
    fn visit(
        n: &str,
        g: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) {
        match state.get(n) {
            Some(2) => return,
            Some(1) => panic!("import cycle: {} -> {n}", path.join(" -> ")),
            _ => {}
        }
        state.insert(n.to_string(), 1);
        path.push(n.to_string());
        for m in g.get(n).into_iter().flatten() {
            if g.contains_key(m) {
                visit(m, g, state, path);
            }
        }
        path.pop();
        state.insert(n.to_string(), 2);
    }
    let mut state = BTreeMap::new();
    for n in g.keys() {
        visit(n, &g, &mut state, &mut Vec::new());
    }
}

/// The controllers of the dual-arm task (step 1's `PreAlignController`, step 2's
/// `AlignController`) hold and take no world type: their files name none of the types that hold
/// the truth (the world, its arms' truth, the true objects, the loops that hold a world, the
/// simulated robot), so none of their code paths can read the true grasps, object geometry,
/// kinematics or cameras (issue 18). They meet the world through frames and joint readings.
#[test]
fn the_dual_arm_controllers_name_no_world_type() {
    for file in [
        "tasks/pre_align/controller.rs",
        "tasks/full_task/controller.rs",
    ] {
        let text = std::fs::read_to_string(src().join(file)).unwrap();
        for world_type in [
            "PreAlignWorld",
            "ArmTruth",
            "WorldObjects",
            "PreAlignLoop",
            "AlignLoop",
            "SimRobot",
            ".world",
            "true_objects",
            "set_up_world",
        ] {
            assert!(!text.contains(world_type), "{file} names `{world_type}`");
        }
    }
}

#[test]
fn main_is_thin_and_no_file_is_over_1000_lines() {
    let main = std::fs::read_to_string(src().join("main.rs")).unwrap();
    assert!(
        main.lines().count() < 100,
        "main.rs: {} lines",
        main.lines().count()
    );
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    for f in files {
        let n = std::fs::read_to_string(&f).unwrap().lines().count();
        assert!(n <= 1000, "{}: {n} lines", f.display());
    }
}

#[test]
fn references_are_read_from_paths_in_use_lines_and_code() {
    let r = references("use crate::runtime::summary::X;\nlet a = crate::tasks::pre_align::f();");
    assert_eq!(
        r,
        ["runtime".to_string(), "tasks::pre_align".to_string()]
            .into_iter()
            .collect()
    );
}
