//! Generated sections of the docs: a tool rewrites its own section of a Markdown file (between
//! `<!-- begin NAME -->` and `<!-- end NAME -->`) and leaves the rest, so that two generators can
//! share docs/RESULTS.md and the prose around them stays hand-written.

use crate::error::FileError;
use std::path::Path;

/// Replaces section `name` of the Markdown file at `path` with `body` (appending the section if
/// the file has none, creating the file if it does not exist). Written to a temporary file and
/// renamed, so an interrupted write leaves the old file.
pub fn write_section(path: &Path, name: &str, body: &str) -> Result<(), FileError> {
    let old = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(FileError::io("cannot read", path, e)),
    };
    let new = replace_section(&old, name, body).map_err(|e| match e {
        FileError::Content { reason, .. } => FileError::content(path.display(), None, reason),
        other => other,
    })?;
    let tmp = path.with_extension("md.tmp");
    std::fs::write(&tmp, new).map_err(|e| FileError::io("cannot write", &tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| FileError::io("cannot replace", path, e))
}

/// `text` with section `name` replaced by `body`.
pub fn replace_section(text: &str, name: &str, body: &str) -> Result<String, FileError> {
    let (begin, end) = (format!("<!-- begin {name} -->"), format!("<!-- end {name} -->"));
    let section = format!("{begin}\n{}\n{end}", body.trim_end());
    match (text.find(&begin), text.find(&end)) {
        (Some(b), Some(e)) if b < e => Ok(format!("{}{section}{}", &text[..b], &text[e + end.len()..])),
        (None, None) => {
            let sep = if text.is_empty() || text.ends_with("\n\n") {
                ""
            } else if text.ends_with('\n') {
                "\n"
            } else {
                "\n\n"
            };
            Ok(format!("{text}{sep}{section}\n"))
        }
        _ => Err(FileError::content("the document", None, format!("the markers of section {name} are damaged (expected {begin} ... {end})"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_section_is_replaced_and_the_rest_kept() {
        let text = "# Title\nprose\n<!-- begin a -->\nold\n<!-- end a -->\nmore prose\n";
        let out = replace_section(text, "a", "new\n").unwrap_or_default();
        assert_eq!(out, "# Title\nprose\n<!-- begin a -->\nnew\n<!-- end a -->\nmore prose\n");
        let appended = replace_section(&out, "b", "b body").unwrap_or_default();
        assert!(appended.starts_with(&out) && appended.ends_with("<!-- begin b -->\nb body\n<!-- end b -->\n"), "{appended}");
        assert_eq!(replace_section(&appended, "a", "new").unwrap_or_default(), appended, "idempotent");
        assert!(replace_section("<!-- end a --> <!-- begin a -->", "a", "x").is_err());
        assert!(replace_section("<!-- begin a -->", "a", "x").is_err());
    }
}
