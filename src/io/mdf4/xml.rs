//! The little XML MDF 4 comments need: escaping text into `<TX>` and
//! `<e name="…">` elements, and reading `common_properties` back out of a
//! header comment. Not a general XML parser: only what chainrig writes
//! and the plain `<e name="k">v</e>` form other tools write.

/// Text escaped for an XML element or attribute.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// Undoes [`escape`] (and numeric character references).
pub fn unescape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut rest = s;
    while let Some(i) = rest.find('&') {
        out.push_str(&rest[..i]);
        let tail = &rest[i..];
        let Some(end) = tail.find(';') else {
            out.push_str(tail);
            return out;
        };
        let ent = &tail[1..end];
        let c = match ent {
            "amp" => Some('&'),
            "lt" => Some('<'),
            "gt" => Some('>'),
            "quot" => Some('"'),
            "apos" => Some('\''),
            _ => ent
                .strip_prefix("#x")
                .and_then(|h| u32::from_str_radix(h, 16).ok())
                .or_else(|| ent.strip_prefix('#').and_then(|d| d.parse().ok()))
                .and_then(char::from_u32),
        };
        match c {
            Some(c) => out.push(c),
            None => out.push_str(&tail[..=end]),
        }
        rest = &tail[end + 1..];
    }
    out.push_str(rest);
    out
}

/// The `<e name="key">value</e>` pairs of a comment, in order.
pub fn properties(xml: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut rest = xml;
    while let Some(i) = rest.find("<e name=\"") {
        let tail = &rest[i + "<e name=\"".len()..];
        let Some(q) = tail.find('"') else { break };
        let key = &tail[..q];
        let Some(gt) = tail[q..].find('>') else { break };
        let body = &tail[q + gt + 1..];
        let Some(end) = body.find("</e>") else { break };
        out.push((unescape(key), unescape(&body[..end])));
        rest = &body[end..];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn properties_round_trip_through_escape() {
        let k = "chainrig.bus.1";
        let v = "can<0> & \"x\"";
        let xml = format!(
            "<HDcomment><TX>t</TX><common_properties><e name=\"{}\">{}</e>\
             <e name=\"b\" type=\"string\">&#x41;</e></common_properties></HDcomment>",
            escape(k),
            escape(v)
        );
        assert_eq!(
            properties(&xml),
            vec![(k.to_string(), v.to_string()), ("b".into(), "A".into())]
        );
        assert_eq!(unescape("a &unknown; b &amp"), "a &unknown; b &amp");
    }
}
