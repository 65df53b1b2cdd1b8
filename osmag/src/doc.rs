//! The raw, lossless document model: every element, attribute, tag and comment in source order.
//!
//! Invariants: attribute values and text are stored *unescaped*; whitespace-only text between
//! elements is formatting and is not stored; other text is stored trimmed. Source line numbers
//! are kept for error messages but never take part in equality, so `parse(write(d)) == d`.

use std::fmt::Write as _;

/// A 1-based source line, carried for messages; always compares equal so round trips match.
#[derive(Debug, Clone, Copy, Default)]
pub struct SourceLine(pub u32);

impl PartialEq for SourceLine {
    fn eq(&self, _other: &Self) -> bool {
        true
    }
}

/// One XML element with its attributes and children in source order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Element {
    /// Element name (`node`, `way`, `tag`, or anything unknown).
    pub name: String,
    /// Attributes in source order, values unescaped.
    pub attrs: Vec<(String, String)>,
    /// Child content in source order.
    pub children: Vec<Content>,
    /// Where the element started (for messages only).
    pub line: SourceLine,
}

/// Anything that can sit inside an element or around the root.
#[derive(Debug, Clone, PartialEq)]
pub enum Content {
    /// A child element.
    Element(Element),
    /// `<!-- ... -->`, content as written.
    Comment(String),
    /// Character data (text or CDATA), unescaped and trimmed.
    Text(String),
    /// Processing instruction `<?target data?>`, content as written.
    Pi(String),
    /// `<!DOCTYPE ...>` content as written (prolog only).
    DocType(String),
}

/// A whole OSM XML document: what precedes the root, the root `<osm>`, and what follows it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Document {
    /// Comments / PIs / doctype before the root (the XML declaration is regenerated on write).
    pub prolog: Vec<Content>,
    /// The `<osm>` root element.
    pub root: Element,
    /// Comments / PIs after the root.
    pub epilog: Vec<Content>,
}

impl Element {
    /// Creates an element so editing code can build nodes without touching XML.
    pub fn new(name: &str, attrs: Vec<(String, String)>) -> Element {
        Element {
            name: name.to_string(),
            attrs,
            children: Vec::new(),
            line: SourceLine(0),
        }
    }

    /// The value of the first attribute called `key`.
    pub fn attr(&self, key: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// Child elements, skipping comments and text.
    pub fn child_elements(&self) -> impl Iterator<Item = &Element> {
        self.children.iter().filter_map(|c| match c {
            Content::Element(e) => Some(e),
            _ => None,
        })
    }

    /// `(k, v)` of every well-formed `<tag k v>` child, in order (the OSM key/value tags).
    pub fn tags(&self) -> impl Iterator<Item = (&str, &str)> {
        self.child_elements()
            .filter(|e| e.name == "tag")
            .filter_map(|e| Some((e.attr("k")?, e.attr("v")?)))
    }

    /// The value of the first tag with key `k`.
    pub fn tag(&self, k: &str) -> Option<&str> {
        self.tags().find(|(key, _)| *key == k).map(|(_, v)| v)
    }

    /// Appends a `<tag k v/>` child, for building new nodes.
    pub fn push_tag(&mut self, k: &str, v: &str) {
        self.children.push(Content::Element(Element::new(
            "tag",
            vec![("k".into(), k.into()), ("v".into(), v.into())],
        )));
    }

    /// The element's 1-based source line (0 when built in memory).
    pub fn line(&self) -> u32 {
        self.line.0
    }
}

impl Document {
    /// How many top-level `<node>` elements match `pred` and how many bytes they take as written
    /// (at their place in a file): the storage cost of e.g. fingerprints vs AP nodes.
    pub fn node_storage(&self, mut pred: impl FnMut(&Element) -> bool) -> (usize, usize) {
        let mut buf = String::new();
        let mut count = 0;
        let mut bytes = 0;
        for e in self.elements_named("node").filter(|e| pred(e)) {
            buf.clear();
            write_element(&mut buf, e, 1);
            count += 1;
            bytes += buf.len();
        }
        (count, bytes)
    }

    /// Top-level elements of the root (nodes, ways, relations, bounds, unknown ones).
    pub fn elements(&self) -> impl Iterator<Item = &Element> {
        self.root.child_elements()
    }

    /// Top-level elements called `name`.
    pub fn elements_named<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a Element> + 'a {
        self.elements().filter(move |e| e.name == name)
    }

    /// Number of `<node>` elements.
    pub fn node_count(&self) -> usize {
        self.elements_named("node").count()
    }

    /// Number of `<way>` elements.
    pub fn way_count(&self) -> usize {
        self.elements_named("way").count()
    }

    /// Number of `<relation>` elements.
    pub fn relation_count(&self) -> usize {
        self.elements_named("relation").count()
    }

    /// Smallest integer id among nodes, ways and relations (0 if none), to mint new negative ids.
    pub fn min_id(&self) -> i64 {
        self.elements()
            .filter(|e| matches!(e.name.as_str(), "node" | "way" | "relation"))
            .filter_map(|e| e.attr("id")?.trim().parse::<i64>().ok())
            .min()
            .unwrap_or(0)
    }

    /// Removes top-level `<node>` elements for which `pred` is true; returns how many went.
    pub fn remove_nodes_where(&mut self, mut pred: impl FnMut(&Element) -> bool) -> usize {
        let before = self.root.children.len();
        self.root.children.retain(|c| match c {
            Content::Element(e) if e.name == "node" => !pred(e),
            _ => true,
        });
        before - self.root.children.len()
    }

    /// Inserts a node after the last existing `<node>` (before ways), keeping OSM's usual order.
    pub fn insert_node(&mut self, node: Element) {
        let pos = self
            .root
            .children
            .iter()
            .rposition(|c| matches!(c, Content::Element(e) if e.name == "node"))
            .map(|i| i + 1)
            .unwrap_or(0);
        self.root.children.insert(pos, Content::Element(node));
    }

    /// Replaces the top-level node with `id` (as written) in place; false if there is none.
    pub fn replace_node(&mut self, id: i64, node: Element) -> bool {
        for c in self.root.children.iter_mut() {
            if let Content::Element(e) = c
                && e.name == "node"
                && e.attr("id").and_then(|s| s.trim().parse::<i64>().ok()) == Some(id)
            {
                *e = node;
                return true;
            }
        }
        false
    }

    /// Renames `latitude`/`longitude` node attributes to `lat`/`lon`, which JOSM requires.
    ///
    /// This is the one deliberate non-lossless edit; writing never does it by itself.
    pub fn normalize_coordinate_attributes(&mut self) {
        for c in self.root.children.iter_mut() {
            if let Content::Element(e) = c
                && e.name == "node"
            {
                for (k, _) in e.attrs.iter_mut() {
                    if k == "latitude" {
                        *k = "lat".into();
                    } else if k == "longitude" {
                        *k = "lon".into();
                    }
                }
            }
        }
    }

    /// Serialises the document as OSM XML (JOSM style: single quotes, two-space indent).
    pub fn to_xml(&self) -> String {
        let mut out = String::with_capacity(64 * 1024);
        out.push_str("<?xml version='1.0' encoding='UTF-8'?>\n");
        for c in &self.prolog {
            write_content(&mut out, c, 0);
        }
        write_element(&mut out, &self.root, 0);
        for c in &self.epilog {
            write_content(&mut out, c, 0);
        }
        out
    }
}

fn indent(out: &mut String, depth: usize) {
    for _ in 0..depth {
        out.push_str("  ");
    }
}

fn write_content(out: &mut String, c: &Content, depth: usize) {
    match c {
        Content::Element(e) => write_element(out, e, depth),
        Content::Comment(s) => {
            indent(out, depth);
            out.push_str("<!--");
            out.push_str(&sanitize_comment(s));
            out.push_str("-->\n");
        }
        Content::Text(s) => {
            indent(out, depth);
            escape_into(out, s, false);
            out.push('\n');
        }
        Content::Pi(s) => {
            indent(out, depth);
            out.push_str("<?");
            out.push_str(&s.replace("?>", "? >"));
            out.push_str("?>\n");
        }
        Content::DocType(s) => {
            out.push_str("<!DOCTYPE ");
            out.push_str(s);
            out.push_str(">\n");
        }
    }
}

/// XML forbids `--` inside comments; the reader rejects such input, so only comments built in
/// memory can contain it, and they get a space inserted so the output stays well-formed.
fn sanitize_comment(s: &str) -> std::borrow::Cow<'_, str> {
    if !s.contains("--") {
        return std::borrow::Cow::Borrowed(s);
    }
    let mut t = s.replace("--", "- -");
    while t.contains("--") {
        t = t.replace("--", "- -");
    }
    std::borrow::Cow::Owned(t)
}

fn write_element(out: &mut String, e: &Element, depth: usize) {
    indent(out, depth);
    out.push('<');
    out.push_str(&e.name);
    for (k, v) in &e.attrs {
        out.push(' ');
        out.push_str(k);
        out.push_str("='");
        escape_into(out, v, true);
        out.push('\'');
    }
    if e.children.is_empty() {
        out.push_str(" />\n");
        return;
    }
    // A lone text child stays inline so no whitespace is added around it.
    if let [Content::Text(t)] = e.children.as_slice() {
        out.push('>');
        escape_into(out, t, false);
        let _ = writeln!(out, "</{}>", e.name);
        return;
    }
    out.push_str(">\n");
    for c in &e.children {
        write_content(out, c, depth + 1);
    }
    indent(out, depth);
    let _ = writeln!(out, "</{}>", e.name);
}

/// Escapes markup characters; in attributes also quotes and whitespace that XML would normalise.
fn escape_into(out: &mut String, s: &str, attr: bool) {
    for ch in s.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '\'' if attr => out.push_str("&apos;"),
            '"' if attr => out.push_str("&quot;"),
            '\t' if attr => out.push_str("&#9;"),
            '\n' if attr => out.push_str("&#10;"),
            '\r' => out.push_str("&#13;"),
            c => out.push(c),
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::read::parse_document;

    #[test]
    fn node_storage_counts_matching_nodes_and_their_written_bytes() {
        let xml = "<osm version='0.6'>\n  <node id='1' lat='1' lon='2'>\n    <tag k='osmAG:node:type' v='AP' />\n  </node>\n  <node id='2' lat='1' lon='2' />\n</osm>\n";
        let doc = parse_document(xml, "t.osm").unwrap();
        let (n, bytes) = doc.node_storage(|e| e.tag("osmAG:node:type") == Some("AP"));
        assert_eq!(n, 1);
        // The AP node as written: open tag, one tag line, close tag, each with its indent.
        let ap =
            "  <node id='1' lat='1' lon='2'>\n    <tag k='osmAG:node:type' v='AP' />\n  </node>\n";
        assert_eq!(bytes, ap.len());
        assert_eq!(doc.node_storage(|_| true).0, 2);
    }
}
