//! The two pieces every self-contained HTML report needs: escaped text and
//! charts inlined as SVG (so the page is one file that opens anywhere).

use std::path::Path;

/// `s` escaped for HTML text and attribute values.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The SVG text of a chart, without its XML prolog, to inline; a visible
/// note where the chart is missing.
pub fn inline_svg(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    match text.find("<svg") {
        Some(i) => text[i..].to_string(),
        None => format!(
            "<p>(missing chart {})</p>",
            esc(&path.display().to_string())
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup() {
        assert_eq!(
            esc("<a href=\"x\">&</a>"),
            "&lt;a href=&quot;x&quot;&gt;&amp;&lt;/a&gt;"
        );
    }
}
