use std::mem::{align_of, offset_of, size_of};

use crate::{Fields, Message, MessageVisitor, NAME_LEN, Name, Scalar, Visitor, visit_messages};

/// One struct's layout.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    /// The Rust type name ([`Fields::NAME`]).
    pub type_name: &'static str,
    pub size: usize,
    pub align: usize,
    /// Every field of its field table (padding is not in it), in table
    /// order, with its byte offset.
    pub fields: Vec<(&'static str, usize)>,
    /// The byte size of each of `fields`.
    pub field_sizes: Vec<usize>,
}

/// Every registered message ([`crate::for_each_message!`]) and every struct
/// inside one ([`Header`](crate::Header), [`Name`], ...), each once, in
/// registry order.
pub fn all() -> Vec<Layout> {
    struct All(Vec<Layout>);
    impl MessageVisitor for All {
        fn visit<T: Message>(&mut self) {
            add(&mut T::zeroed(), &mut self.0);
        }
    }
    let mut a = All(Vec::new());
    visit_messages(&mut a);
    a.0
}

/// `T` and the structs inside it (for a message outside the registry).
pub fn of<T: Message>() -> Vec<Layout> {
    let mut out = Vec::new();
    add(&mut T::zeroed(), &mut out);
    out
}

fn name_layout() -> Layout {
    Layout {
        type_name: "Name",
        size: size_of::<Name>(),
        align: align_of::<Name>(),
        fields: vec![("bytes", offset_of!(Name, bytes))],
        field_sizes: vec![NAME_LEN],
    }
}

/// `value`'s layout, then those of the structs inside it not in `out` yet.
fn add<F: Fields>(value: &mut F, out: &mut Vec<Layout>) {
    if out.iter().any(|l| l.type_name == F::NAME) {
        return;
    }
    let slot = out.len();
    out.push(Layout {
        type_name: F::NAME,
        size: size_of::<F>(),
        align: align_of::<F>(),
        fields: Vec::new(),
        field_sizes: Vec::new(),
    });
    let mut c = Offsets {
        base: address(value),
        fields: Vec::new(),
        sizes: Vec::new(),
        nested: out,
    };
    value.visit(&mut c);
    let (fields, sizes) = (c.fields, c.sizes);
    out[slot].fields = fields;
    out[slot].field_sizes = sizes;
}

fn address<T: ?Sized>(v: &T) -> usize {
    (v as *const T).addr()
}

/// Reads each field's offset off its address in a value of the struct.
struct Offsets<'a> {
    base: usize,
    fields: Vec<(&'static str, usize)>,
    sizes: Vec<usize>,
    nested: &'a mut Vec<Layout>,
}

impl Offsets<'_> {
    fn field<T: ?Sized>(&mut self, name: &'static str, v: &T) {
        self.fields.push((name, address(v) - self.base));
        self.sizes.push(size_of_val(v));
    }
}

impl Visitor for Offsets<'_> {
    fn scalar<S: Scalar>(&mut self, name: &'static str, v: &mut S, _: &'static str) {
        self.field(name, v);
    }
    fn array<S: Scalar>(&mut self, name: &'static str, v: &mut [S], _: Option<usize>, _: &str) {
        self.field(name, v);
    }
    fn vec3s(&mut self, name: &'static str, v: &mut [[f64; 3]], _: &'static str) {
        self.field(name, v);
    }
    fn name(&mut self, name: &'static str, v: &mut Name, _: &'static str) {
        self.field(name, v);
        if !self.nested.iter().any(|l| l.type_name == "Name") {
            self.nested.push(name_layout());
        }
    }
    fn object<F: Fields>(&mut self, name: &'static str, v: &mut F, _: &'static str) {
        self.field(name, v);
        add(v, self.nested);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{
        HandCommand, HandImageLandmarks, HandLandmarks, HandState, Header, JointPrediction,
        JointTargets, StageStatus,
    };

    fn layout<'a>(all: &'a [Layout], name: &str) -> &'a Layout {
        all.iter().find(|l| l.type_name == name).unwrap()
    }

    fn offset(l: &Layout, field: &str) -> usize {
        l.fields.iter().find(|(f, _)| *f == field).unwrap().1
    }

    #[test]
    fn offsets_are_the_compilers() {
        let all = all();
        let names: Vec<&str> = all.iter().map(|l| l.type_name).collect();
        assert_eq!(
            names,
            [
                "HandLandmarks",
                "Header",
                "WristPose",
                "JointTargets",
                "Name",
                "HandCommand",
                "Registers",
                "HandState",
                "StageStatus",
                "LatencySummary",
                "HandImageLandmarks",
                "JointPrediction"
            ]
        );
        let l = layout(&all, "HandLandmarks");
        assert_eq!(offset(l, "points"), offset_of!(HandLandmarks, points));
        assert_eq!(
            offset(l, "confidence"),
            offset_of!(HandLandmarks, confidence)
        );
        assert_eq!(l.size, size_of::<HandLandmarks>());
        let l = layout(&all, "JointTargets");
        assert_eq!(offset(l, "raw"), offset_of!(JointTargets, raw));
        assert_eq!(
            offset(l, "iterations"),
            offset_of!(JointTargets, iterations)
        );
        let l = layout(&all, "HandCommand");
        assert_eq!(offset(l, "registers"), offset_of!(HandCommand, registers));
        let l = layout(&all, "HandState");
        assert_eq!(offset(l, "effort"), offset_of!(HandState, effort));
        assert_eq!(
            offset(l, "wake_lateness_ns"),
            offset_of!(HandState, wake_lateness_ns)
        );
        let l = layout(&all, "StageStatus");
        assert_eq!(offset(l, "counters"), offset_of!(StageStatus, counters));
        let l = layout(&all, "Header");
        assert_eq!(offset(l, "sequence"), offset_of!(Header, sequence));
        assert_eq!(layout(&all, "Name").size, NAME_LEN);
        let l = layout(&all, "HandImageLandmarks");
        assert_eq!(offset(l, "points"), offset_of!(HandImageLandmarks, points));
        assert_eq!(offset(l, "crop"), offset_of!(HandImageLandmarks, crop));
        assert_eq!(l.size, size_of::<HandImageLandmarks>());
        let l = layout(&all, "JointPrediction");
        assert_eq!(offset(l, "joints"), offset_of!(JointPrediction, joints));
        assert_eq!(
            offset(l, "inference_ns"),
            offset_of!(JointPrediction, inference_ns)
        );
        assert_eq!(l.size, size_of::<JointPrediction>());
    }

    /// A field table may leave out padding only: the bytes between its
    /// fields (and after the last) are each fewer than the alignment the
    /// next field can have at its offset, so no 8-byte field (nor a struct
    /// holding one) can be missing. Smaller ones can hide in such gaps; the
    /// Python mirror lists every field, padding included, and its layout
    /// test catches those.
    #[test]
    fn field_tables_leave_out_nothing_but_padding() {
        // The largest alignment (up to 8) a field at `off` can have.
        let align_at = |off: usize| 1usize << off.trailing_zeros().min(3);
        let all = all();
        for l in &all {
            assert_eq!(l.fields.first().map(|f| f.1), Some(0), "{}", l.type_name);
            let mut end = 0;
            for (&(name, off), &size) in l.fields.iter().zip(&l.field_sizes) {
                assert!(
                    off >= end,
                    "{}.{name} overlaps the field before it",
                    l.type_name
                );
                assert!(
                    off - end < align_at(off),
                    "{}.{name}: the {} bytes before it are in no field",
                    l.type_name,
                    off - end
                );
                end = off + size;
            }
            assert!(
                l.size - end < l.align,
                "{}: {} trailing bytes are in no field",
                l.type_name,
                l.size - end
            );
        }
    }
}
