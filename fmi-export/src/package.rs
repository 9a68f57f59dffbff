//! Writes a `.fmu`: modelDescription.xml (generated), the shared library under its platform
//! folder, and documentation files the model supplies.

use crate::description;
use crate::model::Model;
use std::fs::File;
use std::io::Write;
use std::path::Path;
use zip::write::SimpleFileOptions;

/// The FMI version of an FMU: the XML's schema, the C API its binary is entered through and the
/// names of its platform folders. One library exports both APIs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FmiVersion {
    V2,
    V3,
}

impl std::str::FromStr for FmiVersion {
    type Err = String;
    fn from_str(s: &str) -> Result<FmiVersion, String> {
        match s {
            "2" | "2.0" => Ok(FmiVersion::V2),
            "3" | "3.0" => Ok(FmiVersion::V3),
            other => Err(format!("FMI version {other:?}: use 2 or 3")),
        }
    }
}

/// A platform an FMU can carry a binary for, named by its FMI 3.0 tuple or by a Rust target.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Platform {
    X86_64Linux,
    Aarch64Linux,
    X86_64Darwin,
    Aarch64Darwin,
    X86_64Windows,
}

/// Executable formats the binary check tells apart.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Format {
    Elf,
    MachO,
    Pe,
}

impl Platform {
    pub const ALL: [Platform; 5] = [Platform::X86_64Linux, Platform::Aarch64Linux, Platform::X86_64Darwin, Platform::Aarch64Darwin, Platform::X86_64Windows];

    /// The FMI 3.0 platform tuple (the folder under binaries/).
    pub fn tuple(self) -> &'static str {
        match self {
            Platform::X86_64Linux => "x86_64-linux",
            Platform::Aarch64Linux => "aarch64-linux",
            Platform::X86_64Darwin => "x86_64-darwin",
            Platform::Aarch64Darwin => "aarch64-darwin",
            Platform::X86_64Windows => "x86_64-windows",
        }
    }

    /// The Rust targets that build for it.
    pub fn rust_targets(self) -> &'static [&'static str] {
        match self {
            Platform::X86_64Linux => &["x86_64-unknown-linux-gnu"],
            Platform::Aarch64Linux => &["aarch64-unknown-linux-gnu"],
            Platform::X86_64Darwin => &["x86_64-apple-darwin"],
            Platform::Aarch64Darwin => &["aarch64-apple-darwin"],
            Platform::X86_64Windows => &["x86_64-pc-windows-msvc", "x86_64-pc-windows-gnu"],
        }
    }

    /// The folder under binaries/ for an FMI version. FMI 2.0 names only win64, linux64 and
    /// darwin64 for 64-bit hosts, so both macOS architectures share darwin64 (one universal
    /// binary would have to serve both) and ARM Linux, which 2.0 does not name, keeps the FMI
    /// 3.0 tuple.
    pub fn folder(self, version: FmiVersion) -> &'static str {
        match (version, self) {
            (FmiVersion::V3, p) => p.tuple(),
            (FmiVersion::V2, Platform::X86_64Linux) => "linux64",
            (FmiVersion::V2, Platform::Aarch64Linux) => "aarch64-linux",
            (FmiVersion::V2, Platform::X86_64Darwin | Platform::Aarch64Darwin) => "darwin64",
            (FmiVersion::V2, Platform::X86_64Windows) => "win64",
        }
    }

    /// The shared library's file suffix on that platform.
    pub fn library_suffix(self) -> &'static str {
        match self {
            Platform::X86_64Linux | Platform::Aarch64Linux => ".so",
            Platform::X86_64Darwin | Platform::Aarch64Darwin => ".dylib",
            Platform::X86_64Windows => ".dll",
        }
    }

    /// The platform this crate is compiled for.
    pub fn host() -> Result<Platform, String> {
        let (arch, os) = (std::env::consts::ARCH, std::env::consts::OS);
        let tuple = format!("{arch}-{}", if os == "macos" { "darwin" } else { os });
        Platform::ALL.into_iter().find(|p| p.tuple() == tuple).ok_or_else(|| format!("no FMI platform folder for {arch}-{os}"))
    }

    fn format(self) -> Format {
        match self {
            Platform::X86_64Linux | Platform::Aarch64Linux => Format::Elf,
            Platform::X86_64Darwin | Platform::Aarch64Darwin => Format::MachO,
            Platform::X86_64Windows => Format::Pe,
        }
    }

    fn is_arm(self) -> bool {
        matches!(self, Platform::Aarch64Linux | Platform::Aarch64Darwin)
    }

    /// Refuses a file that is not a shared library for this platform (its header names another
    /// format or architecture), so a merged FMU never carries a binary its importers cannot load.
    pub fn check_binary(self, bytes: &[u8]) -> Result<(), String> {
        let u16_le = |at: usize| bytes.get(at..at + 2).map(|b| u16::from_le_bytes([b[0], b[1]]));
        let u32_le = |at: usize| bytes.get(at..at + 4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
        // (format, arm?) of the file, from its header.
        let found = if bytes.starts_with(b"\x7fELF") {
            match u16_le(18) {
                Some(62) => Some((Format::Elf, false)),
                Some(183) => Some((Format::Elf, true)),
                _ => None,
            }
        } else if u32_le(0) == Some(0xfeed_facf) {
            match u32_le(4) {
                Some(0x0100_0007) => Some((Format::MachO, false)),
                Some(0x0100_000c) => Some((Format::MachO, true)),
                _ => None,
            }
        } else if bytes.starts_with(b"MZ") {
            let pe = u32_le(0x3c).map(|o| o as usize);
            match pe.filter(|&o| bytes.get(o..o + 4) == Some(b"PE\0\0")).and_then(|o| u16_le(o + 4)) {
                Some(0x8664) => Some((Format::Pe, false)),
                Some(0xaa64) => Some((Format::Pe, true)),
                _ => None,
            }
        } else {
            None
        };
        let name = |f: Format, arm: bool| {
            let arch = if arm { "aarch64" } else { "x86_64" };
            match f {
                Format::Elf => format!("an ELF {arch} file"),
                Format::MachO => format!("a Mach-O {arch} file"),
                Format::Pe => format!("a PE {arch} file"),
            }
        };
        match found {
            Some((f, arm)) if f == self.format() && arm == self.is_arm() => Ok(()),
            Some((f, arm)) => Err(format!("it is {}, not a library for {}", name(f, arm), self.tuple())),
            None => Err(format!("it is not a 64-bit x86_64 or aarch64 ELF, Mach-O or PE library (wanted one for {})", self.tuple())),
        }
    }
}

impl std::str::FromStr for Platform {
    type Err = String;
    /// An FMI 3.0 tuple (`aarch64-darwin`) or a Rust target (`aarch64-apple-darwin`).
    fn from_str(s: &str) -> Result<Platform, String> {
        Platform::ALL.into_iter().find(|p| p.tuple() == s || p.rust_targets().contains(&s)).ok_or_else(|| {
            let known: Vec<String> = Platform::ALL.iter().map(|p| format!("{} ({})", p.tuple(), p.rust_targets().join(", "))).collect();
            format!("unknown platform {s:?}; known: {}", known.join("; "))
        })
    }
}

/// File name of a cdylib called `lib` as cargo writes it on this host, e.g. `libquadrotor.so`.
pub fn cdylib_file(lib: &str) -> String {
    format!("{}{lib}{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX)
}

/// The library's path inside the FMU: `binaries/<platform folder>/<modelIdentifier><suffix>`.
pub fn binary_entry<M: Model>(version: FmiVersion, platform: Platform) -> String {
    format!("binaries/{}/{}{}", platform.folder(version), M::INFO.identifier, platform.library_suffix())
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

/// Packages the model's libraries (one per platform: the cdylib built here and any built on
/// other machines) into an FMU of `version` at `out`, with `documents` (path inside the FMU,
/// content) added. Every library is checked to be one for its platform; two libraries for one
/// folder are refused. Writes to a temporary file first, so a failure never leaves a
/// half-written FMU behind.
pub fn write_fmu<M: Model>(version: FmiVersion, libraries: &[(Platform, &Path)], out: &Path, documents: &[(&str, &[u8])]) -> Result<(), String> {
    write_fmu_dated::<M>(version, libraries, out, documents, &packaging_date()?)
}

/// As [`write_fmu`], with the XML's generationDateAndTime given (a documentation page that
/// states the date then says the same one).
pub fn write_fmu_dated<M: Model>(
    version: FmiVersion,
    libraries: &[(Platform, &Path)],
    out: &Path,
    documents: &[(&str, &[u8])],
    date: &str,
) -> Result<(), String> {
    let xml = match version {
        FmiVersion::V3 => description::xml::<M>(),
        FmiVersion::V2 => description::xml2::<M>()?,
    };
    let xml = description::with_generation_date(xml, date);
    if libraries.is_empty() {
        return Err("no library to package".into());
    }
    let mut binaries: Vec<(String, Vec<u8>)> = Vec::new();
    for (i, (platform, path)) in libraries.iter().enumerate() {
        let bytes = std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        platform.check_binary(&bytes).map_err(|e| format!("{} cannot be the {} binary: {e}", path.display(), platform.tuple()))?;
        let entry = binary_entry::<M>(version, *platform);
        if let Some((other, _)) = libraries[..i].iter().find(|(p, _)| binary_entry::<M>(version, *p) == entry) {
            return Err(format!("{} and {} would both be {entry} (FMI {version:?} has one folder for both)", other.tuple(), platform.tuple()));
        }
        binaries.push((entry, bytes));
    }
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
        let mut entries: Vec<(&str, &[u8])> = vec![("modelDescription.xml", xml.as_bytes())];
        entries.extend(binaries.iter().map(|(name, bytes)| (name.as_str(), bytes.as_slice())));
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
/// When the FMU is packaged, as FMI's xs:dateTime in UTC: `SOURCE_DATE_EPOCH` when set
/// (reproducible builds: the same sources give the same FMU byte for byte), else now.
pub fn packaging_date() -> Result<String, String> {
    let seconds = match std::env::var("SOURCE_DATE_EPOCH") {
        Ok(text) => text.trim().parse().map_err(|_| format!("SOURCE_DATE_EPOCH = {text:?} is not a number of seconds"))?,
        Err(_) => {
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).map_err(|e| format!("the clock is before 1970: {e}"))?
        }
    };
    Ok(description::utc_date_time(seconds))
}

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
    fn platforms_parse_by_tuple_and_rust_target_and_check_headers() {
        assert_eq!("aarch64-apple-darwin".parse::<Platform>(), Ok(Platform::Aarch64Darwin));
        assert_eq!("x86_64-linux".parse::<Platform>(), Ok(Platform::X86_64Linux));
        assert!("riscv64-linux".parse::<Platform>().unwrap_err().contains("x86_64-windows"));
        assert_eq!(Platform::X86_64Windows.folder(FmiVersion::V2), "win64");
        assert_eq!(Platform::Aarch64Darwin.folder(FmiVersion::V2), Platform::X86_64Darwin.folder(FmiVersion::V2));
        let mut elf = b"\x7fELF".to_vec();
        elf.resize(20, 0);
        elf[18] = 62;
        assert_eq!(Platform::X86_64Linux.check_binary(&elf), Ok(()));
        assert!(Platform::Aarch64Linux.check_binary(&elf).unwrap_err().contains("ELF x86_64"));
        assert!(Platform::X86_64Darwin.check_binary(&elf).is_err());
        let mut macho = 0xfeed_facf_u32.to_le_bytes().to_vec();
        macho.extend(0x0100_000c_u32.to_le_bytes());
        assert_eq!(Platform::Aarch64Darwin.check_binary(&macho), Ok(()));
        let mut pe = vec![0u8; 0x90];
        pe[..2].copy_from_slice(b"MZ");
        pe[0x3c] = 0x80;
        pe[0x80..0x84].copy_from_slice(b"PE\0\0");
        pe[0x84..0x86].copy_from_slice(&0x8664_u16.to_le_bytes());
        assert_eq!(Platform::X86_64Windows.check_binary(&pe), Ok(()));
        assert!(Platform::X86_64Windows.check_binary(b"MZ").is_err());
        assert!(Platform::X86_64Linux.check_binary(b"").is_err());
    }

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
