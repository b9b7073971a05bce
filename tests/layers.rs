//! The layering of docs/DESIGN.md holds in the tree: no crate imports one of its own layer or
//! above, and no two files of a crate import each other, even through others.
//!
//! It reads the tree as text (Cargo.toml files and the Rust sources), so it needs nothing built.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The layers as docs/DESIGN.md writes them: the fenced block after the marker comment, one
/// layer a line, bottom first: `N  crate crate ...`.
fn layers() -> BTreeMap<String, usize> {
    let design = fs::read_to_string(root().join("docs/DESIGN.md")).unwrap();
    let mut lines = design
        .lines()
        .skip_while(|l| !l.contains("<!-- layers: read by tests/layers.rs -->"));
    assert!(
        lines.next().is_some(),
        "docs/DESIGN.md has no layers block (the marker comment is gone)"
    );
    let mut lines = lines.skip_while(|l| !l.starts_with("```"));
    lines.next();
    let mut out = BTreeMap::new();
    for line in lines.take_while(|l| !l.starts_with("```")) {
        let mut words = line.split_whitespace();
        let Some(n) = words.next() else { continue };
        let n: usize = n
            .parse()
            .unwrap_or_else(|_| panic!("a layer line starts with its number: `{line}`"));
        for name in words {
            assert!(
                out.insert(name.to_owned(), n).is_none(),
                "{name} stands in two layers"
            );
        }
    }
    assert!(
        !out.is_empty(),
        "the layers block of docs/DESIGN.md is empty"
    );
    out
}

/// A crate's folder and name, for every package of the workspace.
fn packages() -> Vec<(PathBuf, String)> {
    let top = fs::read_to_string(root().join("Cargo.toml")).unwrap();
    let members: Vec<String> = {
        let start = top.find("members = [").expect("workspace members");
        let end = start + top[start..].find(']').unwrap();
        top[start..end]
            .split('"')
            .skip(1)
            .step_by(2)
            .map(str::to_owned)
            .collect()
    };
    let mut dirs = vec![root()];
    dirs.extend(members.iter().map(|m| root().join(m)));
    dirs.into_iter()
        .map(|dir| {
            let toml = fs::read_to_string(dir.join("Cargo.toml")).unwrap();
            let name = package_name(&toml);
            (dir, name)
        })
        .collect()
}

fn package_name(toml: &str) -> String {
    let package = &toml[toml.find("[package]").expect("a [package] table")..];
    let line = package
        .lines()
        .find(|l| l.trim_start().starts_with("name"))
        .expect("a package name");
    line.split('"').nth(1).unwrap().to_owned()
}

/// The hil crates named in a manifest's dependency tables (normal, dev and build).
fn hil_dependencies(toml: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut in_deps = false;
    for line in toml.lines() {
        let t = line.trim();
        if t.starts_with('[') {
            in_deps = matches!(
                t,
                "[dependencies]" | "[dev-dependencies]" | "[build-dependencies]"
            );
            continue;
        }
        if in_deps {
            let key = t.split(['.', '=', ' ']).next().unwrap_or("");
            if key == "hil" || key.starts_with("hil-") {
                out.insert(key.to_owned());
            }
        }
    }
    out
}

#[test]
fn every_crate_imports_only_crates_of_the_layers_below_it() {
    let layers = layers();
    let mut wrong = Vec::new();
    for (dir, name) in packages() {
        let Some(&mine) = layers.get(&name) else {
            wrong.push(format!("{name} is in no layer of docs/DESIGN.md"));
            continue;
        };
        let toml = fs::read_to_string(dir.join("Cargo.toml")).unwrap();
        for dep in hil_dependencies(&toml) {
            match layers.get(&dep) {
                None => wrong.push(format!("{name} imports {dep}, which is in no layer")),
                Some(&theirs) if theirs >= mine => wrong.push(format!(
                    "{name} (layer {mine}) imports {dep} (layer {theirs})"
                )),
                Some(_) => {}
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "the layering is broken:\n{}",
        wrong.join("\n")
    );
}

/// One crate's modules: module path → file.
struct Crate {
    modules: BTreeMap<Vec<String>, PathBuf>,
    /// `pub use a::b::Name` in the crate root: Name → its module path.
    reexports: BTreeMap<String, Vec<String>>,
}

fn rs_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rs_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

fn module_path(src: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src).unwrap();
    let mut parts: Vec<String> = rel
        .iter()
        .map(|s| s.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap();
    match last.as_str() {
        "lib.rs" | "mod.rs" => {}
        other => parts.push(other.trim_end_matches(".rs").to_owned()),
    }
    parts
}

/// The code of a line: without its `//` comment (doc comments included).
fn code(line: &str) -> &str {
    line.find("//").map_or(line, |i| &line[..i])
}

fn ident_at(s: &str) -> &str {
    let end = s
        .find(|c: char| !(c.is_alphanumeric() || c == '_'))
        .unwrap_or(s.len());
    &s[..end]
}

/// The paths at `s`, one per item: `a::b;` gives [a::b], `{a::X, b::{Y, Z}, c}` gives
/// [a::X, b::{Y, Z}, c] (each resolved as deep as it names modules).
fn paths_at(s: &str) -> Vec<&str> {
    let Some(rest) = s.strip_prefix('{') else {
        return vec![s];
    };
    let mut out = Vec::new();
    let mut depth = 0;
    let mut start = 0;
    for (i, ch) in rest.char_indices() {
        match ch {
            '{' => depth += 1,
            '}' if depth == 0 => {
                out.push(rest[start..i].trim());
                break;
            }
            '}' => depth -= 1,
            ',' if depth == 0 => {
                out.push(rest[start..i].trim());
                start = i + 1;
            }
            _ => {}
        }
    }
    out.retain(|p| !p.is_empty());
    out
}

impl Crate {
    fn read(src: &Path) -> Self {
        let mut files = Vec::new();
        rs_files(src, &mut files);
        let modules = files
            .iter()
            .filter(|f| !f.ends_with("main.rs") || !src.join("lib.rs").exists())
            .map(|f| (module_path(src, f), f.clone()))
            .collect();
        let mut reexports = BTreeMap::new();
        let root = ["lib.rs", "main.rs"].map(|f| src.join(f));
        if let Some(root) = root.iter().find(|f| f.exists()) {
            for line in fs::read_to_string(root).unwrap().lines() {
                let Some(path) = code(line).trim().strip_prefix("pub use ") else {
                    continue;
                };
                let path = path.trim_end_matches(';');
                let (module, names) = match path.rsplit_once("::") {
                    Some((m, n)) => (m, n),
                    None => continue,
                };
                let module: Vec<String> = module.split("::").map(str::to_owned).collect();
                let names = names.trim_matches(|c| c == '{' || c == '}');
                for n in names.split(',') {
                    let n = n.trim();
                    if !n.is_empty() {
                        reexports.insert(n.to_owned(), module.clone());
                    }
                }
            }
        }
        Crate { modules, reexports }
    }

    /// The module `names` (after a `crate::` or a `super::`, from `base`) point into: the
    /// deepest one that is a file of this crate.
    fn resolve(&self, base: &[String], rest: &str) -> Option<Vec<String>> {
        let mut cur = base.to_vec();
        let mut s = rest;
        loop {
            let name = ident_at(s);
            if name.is_empty() {
                break;
            }
            let mut next = cur.clone();
            next.push(name.to_owned());
            if self.modules.contains_key(&next) {
                cur = next;
                match s[name.len()..].strip_prefix("::") {
                    Some(more) => s = more,
                    None => break,
                }
            } else if cur.is_empty() {
                // An item of the crate root: where the root re-exports it from, or the root.
                return Some(self.reexports.get(name).cloned().unwrap_or_default());
            } else {
                break;
            }
        }
        Some(cur)
    }

    /// Module → the modules of this crate it imports.
    fn graph(&self) -> BTreeMap<Vec<String>, BTreeSet<Vec<String>>> {
        self.modules
            .iter()
            .map(|(m, f)| (m.clone(), self.imports(m, f)))
            .collect()
    }

    /// The modules of this crate that `file` (module `me`) names.
    fn imports(&self, me: &[String], file: &Path) -> BTreeSet<Vec<String>> {
        let text = fs::read_to_string(file).unwrap();
        let is_root = me.is_empty();
        let mut out = BTreeSet::new();
        // Inside an inline module (`mod tests { ... }`) `super` is this very file.
        let mut inline_mod = false;
        for line in text.lines() {
            let c = code(line);
            let t = c.trim_start();
            if (t.starts_with("mod ") || t.starts_with("pub mod ")) && t.trim_end().ends_with('{') {
                inline_mod = true;
            }
            if is_root && (t.starts_with("pub use ") || t.starts_with("pub mod ")) {
                continue;
            }
            let mut rest = c;
            while let Some(i) = rest.find("crate::").or_else(|| rest.find("super::")) {
                let (base, after) = if rest[i..].starts_with("crate::") {
                    (Vec::new(), &rest[i + 7..])
                } else {
                    let mut base = me.to_vec();
                    let mut after = &rest[i..];
                    if !inline_mod {
                        base.pop();
                    }
                    after = &after[7..];
                    while let Some(more) = after.strip_prefix("super::") {
                        base.pop();
                        after = more;
                    }
                    (base, after)
                };
                // `$crate::` and `hil_crate::` are not ours.
                let ours = i == 0 || {
                    let before = rest[..i].chars().next_back().unwrap();
                    !(before.is_alphanumeric() || before == '_' || before == '$')
                };
                if ours {
                    for path in paths_at(after) {
                        if let Some(m) = self.resolve(&base, path) {
                            out.insert(m);
                        }
                    }
                }
                rest = &rest[i + 7..];
            }
            // A child named from its parent without `crate::` (`child::f()` in lib.rs, mod.rs).
            for (path, _) in self.modules.range(me.to_vec()..) {
                if path.len() == me.len() + 1 && path.starts_with(me) {
                    let child = path.last().unwrap();
                    let pat = format!("{child}::");
                    let mut s = c;
                    while let Some(i) = s.find(&pat) {
                        let before = s[..i].chars().next_back();
                        if before.is_none_or(|b| !(b.is_alphanumeric() || b == '_' || b == ':')) {
                            out.insert(path.clone());
                        }
                        s = &s[i + pat.len()..];
                    }
                }
            }
        }
        out.remove(me);
        out
    }
}

/// The cycles of a graph: its strongly connected components of more than one node.
fn cycles(graph: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>) -> Vec<Vec<Vec<String>>> {
    // Nodes reachable both ways are in one component; the graphs are small, so by reachability.
    let reach = |from: &Vec<String>| {
        let mut seen = BTreeSet::new();
        let mut todo = vec![from.clone()];
        while let Some(n) = todo.pop() {
            for m in graph.get(&n).into_iter().flatten() {
                if seen.insert(m.clone()) {
                    todo.push(m.clone());
                }
            }
        }
        seen
    };
    let reaches: BTreeMap<_, _> = graph.keys().map(|k| (k.clone(), reach(k))).collect();
    let mut done = BTreeSet::new();
    let mut out = Vec::new();
    for a in graph.keys() {
        if done.contains(a) || !reaches[a].contains(a) {
            continue;
        }
        let comp: Vec<_> = graph
            .keys()
            .filter(|b| reaches[a].contains(*b) && reaches[*b].contains(a))
            .cloned()
            .collect();
        done.extend(comp.iter().cloned());
        out.push(comp);
    }
    out
}

#[test]
fn no_two_files_of_a_crate_import_each_other() {
    let mut found = Vec::new();
    for (dir, name) in packages() {
        let src = dir.join("src");
        let krate = Crate::read(&src);
        let graph = krate.graph();
        for cycle in cycles(&graph) {
            let files: Vec<String> = cycle
                .iter()
                .map(|m| {
                    krate.modules[m]
                        .strip_prefix(root())
                        .unwrap()
                        .display()
                        .to_string()
                })
                .collect();
            found.push(format!("{name}: {}", files.join(" ↔ ")));
        }
    }
    assert!(found.is_empty(), "import circles:\n{}", found.join("\n"));
}

#[test]
fn the_circle_finder_finds_a_circle_through_three_files() {
    let m = |s: &str| vec![s.to_owned()];
    let graph = BTreeMap::from([
        (m("a"), BTreeSet::from([m("b")])),
        (m("b"), BTreeSet::from([m("c")])),
        (m("c"), BTreeSet::from([m("a")])),
        (m("d"), BTreeSet::from([m("a")])),
    ]);
    assert_eq!(cycles(&graph), vec![vec![m("a"), m("b"), m("c")]]);
}

#[test]
fn a_grouped_import_names_each_path_it_takes() {
    assert_eq!(paths_at("{a::X, b::{Y, Z}, c}"), ["a::X", "b::{Y, Z}", "c"]);
    assert_eq!(paths_at("law::Command;"), ["law::Command;"]);
}

#[test]
fn two_files_that_import_each_other_are_found_as_a_circle() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src");
    fs::create_dir_all(src.join("laws")).unwrap();
    let write = |f: &str, s: &str| fs::write(src.join(f), s).unwrap();
    write(
        "lib.rs",
        "pub mod law;\npub mod laws;\npub use law::DesignError;\n",
    );
    // law.rs dispatches to the laws, which take their error from law.rs: the old circle.
    write(
        "law.rs",
        "use crate::laws::lqr;\npub struct DesignError;\n#[cfg(test)]\nmod tests {\n    use super::*;\n}\n",
    );
    write("laws/mod.rs", "pub mod lqr;\npub mod fl;\n");
    write("laws/lqr.rs", "use crate::DesignError;\n");
    write(
        "laws/fl.rs",
        "use super::lqr;\n// crate::law is only named in a comment\n",
    );
    let krate = Crate::read(&src);
    let graph = krate.graph();
    let s = |p: &[&str]| p.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    assert!(graph[&s(&["laws", "fl"])].contains(&s(&["laws", "lqr"])));
    assert!(!graph[&s(&["laws", "fl"])].contains(&s(&["law"])));
    assert_eq!(
        cycles(&graph),
        vec![vec![s(&["law"]), s(&["laws", "lqr"])]],
        "the re-exported error leads back to law.rs"
    );
}
