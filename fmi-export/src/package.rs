//! Writes a `.fmu`: modelDescription.xml (generated), the shared library under its platform
//! folder, and documentation files the model supplies.

use crate::description;
use crate::model::Model;
use std::fs::File;
use std::io::Write;
use std::path::Path;
use zip::write::SimpleFileOptions;

/// The FMI 3.0 platform folder of the host this crate is compiled for (`<arch>-<os>`).
pub fn host_platform() -> Result<&'static str, String> {
    match (std::env::consts::ARCH, std::env::consts::OS) {
        ("x86_64", "linux") => Ok("x86_64-linux"),
        ("aarch64", "linux") => Ok("aarch64-linux"),
        ("x86_64", "macos") => Ok("x86_64-darwin"),
        ("aarch64", "macos") => Ok("aarch64-darwin"),
        ("x86_64", "windows") => Ok("x86_64-windows"),
        (arch, os) => Err(format!("no FMI platform folder for {arch}-{os}")),
    }
}

/// File name of a cdylib called `lib` as cargo writes it on this host, e.g. `libquadrotor.so`.
pub fn cdylib_file(lib: &str) -> String {
    format!("{}{lib}{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX)
}

/// The library's path inside the FMU: `binaries/<platform>/<modelIdentifier>.<so|dylib|dll>`.
pub fn binary_entry<M: Model>() -> Result<String, String> {
    Ok(format!("binaries/{}/{}{}", host_platform()?, M::INFO.identifier, std::env::consts::DLL_SUFFIX))
}

/// Finds the cdylib `lib` built next to the running executable: cargo puts it in
/// target/<profile>/ when its crate is built itself, and only in target/<profile>/deps/ when it
/// is built as a dependency (as `cargo run -p <a binary>` does); tests run in deps/.
pub fn library_next_to_exe(lib: &str, build_hint: &str) -> Result<std::path::PathBuf, String> {
    let file = cdylib_file(lib);
    let exe = std::env::current_exe().map_err(|e| format!("cannot locate the running executable: {e}"))?;
    let dir = exe.parent().ok_or("the executable has no parent directory")?;
    let candidates = [dir.join(&file), dir.join("deps").join(&file), dir.join("..").join(&file)];
    candidates.into_iter().find(|c| c.is_file()).ok_or_else(|| format!("{file} not found next to {}: {build_hint}", exe.display()))
}

/// Packages `library` (the built cdylib of model `M`) into an FMU at `out`, with `documents`
/// (path inside the FMU, content) added. Writes to a temporary file first, so a failure never
/// leaves a half-written FMU behind.
pub fn write_fmu<M: Model>(library: &Path, out: &Path, documents: &[(&str, &[u8])]) -> Result<(), String> {
    let binary = std::fs::read(library).map_err(|e| format!("cannot read {}: {e}", library.display()))?;
    let entry = binary_entry::<M>()?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    }
    // A name of its own per writer: parallel runs may package the same FMU at the same time,
    // and the final rename is atomic.
    static WRITES: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = WRITES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = out.with_extension(format!("fmu.{}.{n}.partial", std::process::id()));
    let result = (|| -> Result<(), String> {
        let file = File::create(&tmp).map_err(|e| format!("cannot create {}: {e}", tmp.display()))?;
        let mut zip = zip::ZipWriter::new(file);
        let options = SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
        let xml = description::xml::<M>();
        let mut entries: Vec<(&str, &[u8])> = vec![("modelDescription.xml", xml.as_bytes()), (&entry, &binary)];
        entries.extend_from_slice(documents);
        for (name, bytes) in entries {
            zip.start_file(name, options).map_err(|e| format!("zip {name}: {e}"))?;
            zip.write_all(bytes).map_err(|e| format!("zip {name}: {e}"))?;
        }
        zip.finish().map_err(|e| format!("zip: {e}"))?;
        std::fs::rename(&tmp, out).map_err(|e| format!("cannot move {} to {}: {e}", tmp.display(), out.display()))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// documentation/index.html (FMI 3.0 section 2.5: the entry point tools such as fmpy open) from
/// a Markdown text: headings, paragraphs, lists, tables, code blocks, `code` and **bold**. Not a
/// full Markdown: enough for a model's documentation written plainly.
pub fn markdown_page(title: &str, markdown: &str) -> String {
    let mut html = format!(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{}</title>\n<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto;line-height:1.4}}table{{border-collapse:collapse}}td,th{{border:1px solid #aaa;padding:2px 6px}}pre{{background:#f4f4f4;padding:8px;overflow-x:auto}}</style></head><body>\n",
        description::escape(title)
    );
    let mut lines = markdown.lines().peekable();
    let mut paragraph: Vec<&str> = vec![];
    let flush = |html: &mut String, paragraph: &mut Vec<&str>| {
        if !paragraph.is_empty() {
            html.push_str(&format!("<p>{}</p>\n", inline(&paragraph.join(" "))));
            paragraph.clear();
        }
    };
    while let Some(line) = lines.next() {
        let t = line.trim_start();
        if t.starts_with("```") {
            flush(&mut html, &mut paragraph);
            html.push_str("<pre>");
            for code in lines.by_ref().take_while(|l| !l.trim_start().starts_with("```")) {
                html.push_str(&description::escape(code));
                html.push('\n');
            }
            html.push_str("</pre>\n");
        } else if let Some(level) = (1..=6).find(|&n| t.starts_with(&format!("{} ", "#".repeat(n)))) {
            flush(&mut html, &mut paragraph);
            html.push_str(&format!("<h{level}>{}</h{level}>\n", inline(t[level + 1..].trim())));
        } else if t.starts_with('|') {
            flush(&mut html, &mut paragraph);
            html.push_str("<table>\n");
            let mut row = Some(t);
            let mut first = true;
            while let Some(r) = row {
                let cells: Vec<&str> = r.trim().trim_matches('|').split('|').map(str::trim).collect();
                let separator = cells.iter().all(|c| !c.is_empty() && c.chars().all(|ch| ch == '-' || ch == ':'));
                if !separator {
                    let tag = if first { "th" } else { "td" };
                    html.push_str("<tr>");
                    for c in cells {
                        html.push_str(&format!("<{tag}>{}</{tag}>", inline(c)));
                    }
                    html.push_str("</tr>\n");
                    first = false;
                }
                row = lines.next_if(|l| l.trim_start().starts_with('|')).map(str::trim_start);
            }
            html.push_str("</table>\n");
        } else if t.starts_with("- ") || t.starts_with("* ") {
            flush(&mut html, &mut paragraph);
            html.push_str("<ul>\n");
            let mut item = Some(t);
            while let Some(i) = item {
                let mut text = i[2..].to_string();
                // Continuation lines of the item (indented, not a new item).
                while let Some(more) = lines.next_if(|l| l.starts_with("  ") && !l.trim_start().starts_with("- ")) {
                    text.push(' ');
                    text.push_str(more.trim());
                }
                html.push_str(&format!("<li>{}</li>\n", inline(&text)));
                item = lines.next_if(|l| l.trim_start().starts_with("- ") || l.trim_start().starts_with("* ")).map(str::trim_start);
            }
            html.push_str("</ul>\n");
        } else if t.is_empty() {
            flush(&mut html, &mut paragraph);
        } else {
            paragraph.push(t);
        }
    }
    flush(&mut html, &mut paragraph);
    html.push_str("</body></html>\n");
    html
}

/// Escapes a line and marks up `code` and **bold**.
fn inline(text: &str) -> String {
    let mut out = String::new();
    for (i, part) in description::escape(text).split('`').enumerate() {
        if i % 2 == 1 {
            out.push_str(&format!("<code>{part}</code>"));
        } else {
            for (j, p) in part.split("**").enumerate() {
                if j % 2 == 1 {
                    out.push_str(&format!("<b>{p}</b>"));
                } else {
                    out.push_str(p);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_becomes_a_page() {
        let md =
            "# Title\n\nSome `x < 1` and **bold**\ntext.\n\n| a | b |\n|---|---|\n| 1 | 2 |\n\n- one\n  more\n- two\n\n```\nfn f() -> u8 { 1 }\n```\n## Sub";
        let h = markdown_page("T & U", md);
        assert!(h.contains("<title>T &amp; U</title>"));
        assert!(h.contains("<h1>Title</h1>") && h.contains("<h2>Sub</h2>"));
        assert!(h.contains("<p>Some <code>x &lt; 1</code> and <b>bold</b> text.</p>"), "{h}");
        assert!(h.contains("<tr><th>a</th><th>b</th></tr>\n<tr><td>1</td><td>2</td></tr>"), "{h}");
        assert!(h.contains("<li>one more</li>") && h.contains("<li>two</li>"), "{h}");
        assert!(h.contains("<pre>fn f() -&gt; u8 { 1 }\n</pre>"), "{h}");
    }
}
