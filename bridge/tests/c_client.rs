//! clients/c/quadhil_protocol.h, the header-only C codec for firmware: its test program,
//! compiled with the system C compiler (`$CC`, else `cc`) as strictly as C99 allows, checks
//! every worked example of docs/PROTOCOL.md and the refusals against the specification.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used, clippy::panic)]

mod common;

use std::process::Command;

#[test]
fn the_c_codec_reads_and_writes_every_documented_example() {
    let root = common::root();
    let out = common::dir("c-client").join("test_protocol");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".to_string());
    let built = Command::new(&cc)
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-o"])
        .arg(&out)
        .arg(root.join("clients/c/test_protocol.c"))
        .output()
        .unwrap_or_else(|e| panic!("{cc}: {e} (a C compiler is what links Rust here too)"));
    assert!(built.status.success(), "{cc} failed:\n{}", String::from_utf8_lossy(&built.stderr));
    let ran = Command::new(&out).arg(root.join("docs/PROTOCOL.md")).output().unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&ran.stdout), String::from_utf8_lossy(&ran.stderr));
    assert!(ran.status.success() && text.contains("every worked example and refusal checks out"), "{text}");
}
