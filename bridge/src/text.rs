//! Text that came over the network, made safe to print: a peer's Error reason or a telemetry
//! message could otherwise carry terminal escape sequences (retitle the window, clear the
//! screen, move the cursor up and overwrite a line with a fake "done") or bidirectional
//! overrides that show text in another order than it is.

use std::borrow::Cow;

/// Whether `c` may reach a terminal as it is: no C0/C1 control (ESC, CR, BS, BEL, newline and
/// the rest), no DEL, no bidirectional embedding, override or isolate.
fn shown_as_is(c: char) -> bool {
    !(c.is_control() || matches!(c, '\u{200e}' | '\u{200f}' | '\u{202a}'..='\u{202e}' | '\u{2066}'..='\u{2069}'))
}

/// `text` with every character a terminal would act on written out as `\u{..}` instead (so the
/// reader still sees that something was there, and what).
pub fn printable(text: &str) -> Cow<'_, str> {
    if text.chars().all(shown_as_is) {
        return Cow::Borrowed(text);
    }
    let mut out = String::with_capacity(text.len() + 8);
    for c in text.chars() {
        if shown_as_is(c) {
            out.push(c);
        } else {
            out.push_str(&format!("\\u{{{:x}}}", c as u32));
        }
    }
    Cow::Owned(out)
}

#[cfg(test)]
mod tests {
    use super::printable;

    #[test]
    fn escapes_and_overrides_are_written_out_and_plain_text_is_untouched() {
        assert_eq!(printable("trial 3: diverged at 1.5e3 m (ψ = 0.2 rad)"), "trial 3: diverged at 1.5e3 m (ψ = 0.2 rad)");
        let hostile = "ok\x1b]0;owned\x07\x1b[2J\r\x1b[1Adone\n\u{202e}gnp.exe\u{7f}\u{9b}";
        let shown = printable(hostile);
        assert!(!shown.chars().any(|c| c.is_control() || ('\u{2066}'..='\u{2069}').contains(&c) || c == '\u{202e}'), "{shown:?}");
        assert_eq!(shown, "ok\\u{1b}]0;owned\\u{7}\\u{1b}[2J\\u{d}\\u{1b}[1Adone\\u{a}\\u{202e}gnp.exe\\u{7f}\\u{9b}");
    }
}
