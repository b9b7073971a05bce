//! The command line's file and folder arguments, checked as clap parses them.

/// A value parser of a file the command writes: refused at once, rather than after the run,
/// when its folder does not exist or it is a folder.
pub fn output_file(s: &str) -> Result<std::path::PathBuf, String> {
    let path = std::path::PathBuf::from(s);
    if s.is_empty() {
        return Err("an empty path".into());
    }
    if path.is_dir() {
        return Err(format!("`{s}` is a folder, not a file"));
    }
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() && !dir.is_dir() => Err(format!(
            "the folder `{}` of `{s}` does not exist",
            dir.display()
        )),
        _ => Ok(path),
    }
}

/// A value parser of a folder the command writes into (and creates if need be): not a file.
pub fn output_dir(s: &str) -> Result<std::path::PathBuf, String> {
    let path = std::path::PathBuf::from(s);
    if s.is_empty() {
        Err("an empty path".into())
    } else if path.exists() && !path.is_dir() {
        Err(format!("`{s}` is a file, not a folder"))
    } else {
        Ok(path)
    }
}

/// A value parser of a folder that must exist.
pub fn existing_dir(s: &str) -> Result<std::path::PathBuf, String> {
    let path = std::path::PathBuf::from(s);
    if path.is_dir() {
        Ok(path)
    } else if s.is_empty() {
        Err("an empty path".into())
    } else if path.exists() {
        Err(format!("`{s}` is a file, not a folder"))
    } else {
        Err(format!("the folder `{s}` does not exist"))
    }
}
