//! Writing JSON text straight into a reused byte buffer: the recorder encodes
//! thousands of messages a second, and building a `serde_json::Value` tree
//! first (a map allocation per object, a string per key) cost more than the
//! rest of the recorder together.
//!
//! Numbers and strings are formatted by serde_json itself, so the text is
//! exactly what `serde_json::to_vec` would print for the same values (floats
//! in their shortest round-trip form).

/// A JSON writer with comma bookkeeping. Keys must need no escaping (they are
/// the recorder's own static field names).
pub struct JsonText<'a> {
    out: &'a mut Vec<u8>,
    /// Nothing written yet in the current object or array (or a key was just
    /// written): the next value needs no comma.
    first: bool,
}

impl<'a> JsonText<'a> {
    /// Clears `out` and writes into it.
    pub fn new(out: &'a mut Vec<u8>) -> Self {
        out.clear();
        Self { out, first: true }
    }

    fn sep(&mut self) {
        if !self.first {
            self.out.push(b',');
        }
        self.first = false;
    }

    pub fn begin_object(&mut self) {
        self.sep();
        self.out.push(b'{');
        self.first = true;
    }

    pub fn end_object(&mut self) {
        self.out.push(b'}');
        self.first = false;
    }

    pub fn begin_array(&mut self) {
        self.sep();
        self.out.push(b'[');
        self.first = true;
    }

    pub fn end_array(&mut self) {
        self.out.push(b']');
        self.first = false;
    }

    pub fn key(&mut self, k: &str) {
        debug_assert!(!k.contains(['"', '\\']) && k.is_ascii());
        self.sep();
        self.out.push(b'"');
        self.out.extend_from_slice(k.as_bytes());
        self.out.extend_from_slice(b"\":");
        self.first = true;
    }

    /// A number or string value, as serde_json prints it.
    pub fn value<T: serde::Serialize + ?Sized>(&mut self, v: &T) {
        self.sep();
        serde_json::to_writer(&mut *self.out, v).expect("writing JSON into a Vec cannot fail");
    }

    /// Already-encoded JSON (a constant fragment).
    pub fn raw(&mut self, json: &str) {
        self.sep();
        self.out.extend_from_slice(json.as_bytes());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_text_as_serde_json() {
        let mut buf = Vec::new();
        let mut w = JsonText::new(&mut buf);
        w.begin_object();
        w.key("a");
        w.value(&1.5f64);
        w.key("b");
        w.begin_array();
        for x in [0.1f64, -2.0, 1e-300, 123456789.0] {
            w.value(&x);
        }
        w.end_array();
        w.key("c");
        w.value("q\"uote\n");
        w.key("d");
        w.begin_object();
        w.end_object();
        w.key("e");
        w.raw("[]");
        w.key("f");
        w.value(&u64::MAX);
        w.end_object();
        let expected = serde_json::json!({
            "a": 1.5, "b": [0.1, -2.0, 1e-300, 123456789.0], "c": "q\"uote\n",
            "d": {}, "e": [], "f": u64::MAX
        });
        let parsed: serde_json::Value = serde_json::from_slice(&buf).unwrap();
        assert_eq!(parsed, expected);
        assert_eq!(
            String::from_utf8(buf).unwrap(),
            r#"{"a":1.5,"b":[0.1,-2.0,1e-300,123456789.0],"c":"q\"uote\n","d":{},"e":[],"f":18446744073709551615}"#
        );
    }
}
