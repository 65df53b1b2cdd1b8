//! Streaming XML → [`Document`] with quick-xml; errors carry file, line and column.

use crate::doc::{Content, Document, Element, SourceLine};
use crate::error::MapError;
use quick_xml::Reader;
use quick_xml::XmlVersion;
use quick_xml::events::{BytesStart, Event};

/// Tracks the line of a byte offset incrementally, so per-element lines cost O(file) in total.
struct LineCounter<'a> {
    bytes: &'a [u8],
    pos: usize,
    line: u32,
}

impl LineCounter<'_> {
    fn line_at(&mut self, offset: usize) -> u32 {
        let offset = offset.min(self.bytes.len());
        if offset < self.pos {
            // Never happens for a forward-only reader; recount rather than lie.
            self.pos = 0;
            self.line = 1;
        }
        self.line += self.bytes[self.pos..offset]
            .iter()
            .filter(|&&b| b == b'\n')
            .count() as u32;
        self.pos = offset;
        self.line
    }
}

/// 1-based (line, column-in-characters) of a byte offset in `text`.
pub(crate) fn line_col(text: &str, offset: usize) -> (u32, u32) {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line = before.bytes().filter(|&b| b == b'\n').count() as u32 + 1;
    let line_start = before.rfind('\n').map(|i| i + 1).unwrap_or(0);
    let column = before[line_start..].chars().count() as u32 + 1;
    (line, column)
}

/// Decodes file bytes as UTF-8 (with optional BOM), reporting the first bad byte's position.
pub(crate) fn decode_utf8<'a>(bytes: &'a [u8], file: &str) -> Result<&'a str, MapError> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    std::str::from_utf8(bytes).map_err(|e| {
        let good = e.valid_up_to();
        // Safe: the prefix up to valid_up_to is valid UTF-8 by definition.
        let prefix = std::str::from_utf8(&bytes[..good]).unwrap_or("");
        let (line, column) = line_col(prefix, good);
        MapError::Xml {
            file: file.to_string(),
            line,
            column,
            message: "invalid UTF-8 (osmAG files must be UTF-8)".into(),
        }
    })
}

fn xml_err(file: &str, text: &str, offset: u64, message: String) -> MapError {
    let (line, column) = line_col(text, usize::try_from(offset).unwrap_or(usize::MAX));
    MapError::Xml {
        file: file.to_string(),
        line,
        column,
        message,
    }
}

fn element_from(
    start: &BytesStart<'_>,
    line: u32,
    file: &str,
    text: &str,
    offset: u64,
) -> Result<Element, MapError> {
    let name = start.name().0.to_string();
    let mut attrs = Vec::new();
    for a in start.attributes() {
        let a = a.map_err(|e| xml_err(file, text, offset, format!("in <{name}>: {e}")))?;
        let value = a
            .normalized_value(XmlVersion::Implicit1_0)
            .map_err(|e| xml_err(file, text, offset, format!("in <{name}> attribute: {e}")))?;
        attrs.push((a.key.0.to_string(), value.into_owned()));
    }
    Ok(Element {
        name,
        attrs,
        children: Vec::new(),
        line: SourceLine(line),
    })
}

/// Text collected between markup; flushed (trimmed) when the next markup arrives.
fn flush_text(buf: &mut String, into: &mut Vec<Content>) {
    let t = buf.trim();
    if !t.is_empty() {
        into.push(Content::Text(t.to_string()));
    }
    buf.clear();
}

/// Parses a whole OSM XML document. `file` names the source in error messages.
pub fn parse_document(text: &str, file: &str) -> Result<Document, MapError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut reader = Reader::from_str(text);
    {
        let cfg = reader.config_mut();
        cfg.check_end_names = true;
        cfg.check_comments = true;
        cfg.expand_empty_elements = false;
    }
    let mut lines = LineCounter {
        bytes: text.as_bytes(),
        pos: 0,
        line: 1,
    };
    let mut doc = Document::default();
    let mut stack: Vec<Element> = Vec::new();
    let mut root: Option<Element> = None;
    let mut textbuf = String::new();

    loop {
        let before = reader.buffer_position();
        let ev = match reader.read_event() {
            Ok(ev) => ev,
            Err(e) => return Err(xml_err(file, text, reader.error_position(), e.to_string())),
        };
        // Text belongs to the innermost open element; outside the root only whitespace is allowed.
        if !matches!(ev, Event::Text(_) | Event::CData(_) | Event::GeneralRef(_))
            && !textbuf.is_empty()
        {
            match stack.last_mut() {
                Some(top) => flush_text(&mut textbuf, &mut top.children),
                None => {
                    if !textbuf.trim().is_empty() {
                        return Err(xml_err(
                            file,
                            text,
                            before,
                            "text outside the root element".into(),
                        ));
                    }
                    textbuf.clear();
                }
            }
        }
        match ev {
            Event::Start(s) | Event::Empty(s) if root.is_some() && stack.is_empty() => {
                let _ = s;
                return Err(MapError::NotOsm {
                    file: file.to_string(),
                    line: lines.line_at(before as usize),
                    message: "more than one root element".into(),
                });
            }
            Event::Start(s) => {
                let line = lines.line_at(before as usize);
                let e = element_from(&s, line, file, text, before)?;
                stack.push(e);
            }
            Event::Empty(s) => {
                let line = lines.line_at(before as usize);
                let e = element_from(&s, line, file, text, before)?;
                match stack.last_mut() {
                    Some(top) => top.children.push(Content::Element(e)),
                    None => root = Some(e),
                }
            }
            Event::End(_) => {
                let Some(mut e) = stack.pop() else {
                    return Err(xml_err(file, text, before, "unexpected closing tag".into()));
                };
                flush_text(&mut textbuf, &mut e.children);
                match stack.last_mut() {
                    Some(top) => top.children.push(Content::Element(e)),
                    None => root = Some(e),
                }
            }
            Event::Text(t) => textbuf.push_str(&t.xml10_content()),
            Event::CData(c) => textbuf.push_str(&c.xml10_content()),
            Event::GeneralRef(r) => {
                let resolved = match r.resolve_char_ref() {
                    Ok(Some(ch)) => ch.to_string(),
                    Ok(None) => {
                        match quick_xml::escape::resolve_predefined_entity(&r.xml10_content()) {
                            Some(s) => s.to_string(),
                            None => {
                                return Err(xml_err(
                                    file,
                                    text,
                                    before,
                                    format!(
                                        "unknown entity &{};  (only the five predefined XML entities and character references are allowed)",
                                        r.xml10_content()
                                    ),
                                ));
                            }
                        }
                    }
                    Err(e) => return Err(xml_err(file, text, before, e.to_string())),
                };
                if stack.is_empty() {
                    return Err(xml_err(
                        file,
                        text,
                        before,
                        "text outside the root element".into(),
                    ));
                }
                textbuf.push_str(&resolved);
            }
            Event::Comment(c) => {
                let content = Content::Comment(c.xml10_content().into_owned());
                push_misc(&mut stack, &root, &mut doc, content);
            }
            Event::PI(p) => {
                let content = Content::Pi(p.as_ref().to_string());
                push_misc(&mut stack, &root, &mut doc, content);
            }
            Event::DocType(d) => {
                if !stack.is_empty() || root.is_some() {
                    return Err(xml_err(
                        file,
                        text,
                        before,
                        "DOCTYPE after the root element started".into(),
                    ));
                }
                doc.prolog
                    .push(Content::DocType(d.xml10_content().into_owned()));
            }
            Event::Decl(_) => {
                if !stack.is_empty() || root.is_some() {
                    return Err(xml_err(
                        file,
                        text,
                        before,
                        "XML declaration after the root element started".into(),
                    ));
                }
            }
            Event::Eof => break,
        }
    }
    if let Some(open) = stack.last() {
        return Err(xml_err(
            file,
            text,
            text.len() as u64,
            format!(
                "unexpected end of file: <{}> (line {}) is not closed",
                open.name, open.line.0
            ),
        ));
    }
    let Some(root) = root else {
        return Err(xml_err(
            file,
            text,
            text.len() as u64,
            "no root element (expected <osm>)".into(),
        ));
    };
    if root.name != "osm" {
        return Err(MapError::NotOsm {
            file: file.to_string(),
            line: root.line.0,
            message: format!("root element is <{}>, expected <osm>", root.name),
        });
    }
    doc.root = root;
    Ok(doc)
}

fn push_misc(stack: &mut [Element], root: &Option<Element>, doc: &mut Document, c: Content) {
    match stack.last_mut() {
        Some(top) => top.children.push(c),
        None if root.is_none() => doc.prolog.push(c),
        None => doc.epilog.push(c),
    }
}
