//! `--controller-cmd "CMD ARGS"` of `hil run` and `hil bench`: a controller program of the
//! user's, in any language, started in place of `hil controller` and told where and how to fly
//! through environment variables (docs/contract.md), the same ones `hil controller`'s options
//! read.

use std::path::{Path, PathBuf};

/// A command line, split as a POSIX shell would (quotes, backslashes), whose program exists.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ControllerCmd {
    /// As the user wrote it, for the reports.
    pub line: String,
    pub program: PathBuf,
    pub args: Vec<String>,
}

/// A value parser of `--controller-cmd`: refused at once (exit 2) when the line does not split
/// or its program is not an executable file (found in PATH when it names no folder).
pub fn controller_cmd(s: &str) -> Result<ControllerCmd, String> {
    let words = shlex::split(s).ok_or_else(|| {
        format!("`{s}` is not a command line (an unclosed quote or a trailing backslash)")
    })?;
    let Some((first, rest)) = words.split_first() else {
        return Err("an empty command line: name the controller program to run".into());
    };
    let program = find_program(first)
        .ok_or_else(|| format!("`{first}` is not an executable program (nor one in PATH)"))?;
    Ok(ControllerCmd {
        line: s.to_owned(),
        program,
        args: rest.to_vec(),
    })
}

fn executable(p: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    p.metadata()
        .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
}

fn find_program(name: &str) -> Option<PathBuf> {
    if name.contains('/') {
        let p = PathBuf::from(name);
        return executable(&p).then_some(p);
    }
    std::env::var_os("PATH").and_then(|path| {
        std::env::split_paths(&path)
            .map(|dir| dir.join(name))
            .find(|p| executable(p))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_controller_command_splits_like_a_shell_and_its_program_must_exist() {
        let c = controller_cmd("sh -c 'echo \"a b\"'").unwrap();
        assert!(c.program.ends_with("sh"));
        assert_eq!(c.args, ["-c", "echo \"a b\""]);
        for bad in [
            "",
            "   ",
            "'unclosed",
            "/no/such/program",
            "no-such-program-hil-xyz",
        ] {
            assert!(controller_cmd(bad).is_err(), "{bad:?}");
        }
        let dir = tempfile::tempdir().unwrap();
        let plain = dir.path().join("plain.txt");
        std::fs::write(&plain, "not a program").unwrap();
        let line = plain.display().to_string();
        assert!(controller_cmd(&line).is_err(), "not executable");
    }
}
