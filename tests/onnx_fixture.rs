//! Hand-written ONNX models with the TransDexNet contract, for testing what
//! the daemon does with a model that misbehaves (NaN, values far outside the
//! joint limits, the wrong joints): the real runtime loads and runs them
//! like any exported model. Written here (a few protobuf fields, no `onnx`
//! package) so the tests need nothing beyond ONNX Runtime.
//!
//! The graph: `joints = Flatten(ReduceMean(image, axes [2, 3])) · W + b`,
//! W 3 × n all `weight`, b all `bias`: [B, 3, 224, 224] → [B, n].

fn varint(out: &mut Vec<u8>, mut v: u64) {
    loop {
        let b = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(b);
            return;
        }
        out.push(b | 0x80);
    }
}

fn int_field(out: &mut Vec<u8>, field: u32, v: i64) {
    varint(out, u64::from(field) << 3);
    varint(out, v as u64);
}

fn bytes_field(out: &mut Vec<u8>, field: u32, b: &[u8]) {
    varint(out, (u64::from(field) << 3) | 2);
    varint(out, b.len() as u64);
    out.extend_from_slice(b);
}

fn msg(f: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
    let mut v = Vec::new();
    f(&mut v);
    v
}

const FLOAT: i64 = 1;

/// ValueInfoProto of a float tensor; `None` dims are the dynamic batch.
fn value_info(name: &str, dims: &[Option<i64>]) -> Vec<u8> {
    let shape = msg(|s| {
        for d in dims {
            let dim = msg(|m| match d {
                Some(v) => int_field(m, 1, *v),
                None => bytes_field(m, 2, b"batch"),
            });
            bytes_field(s, 1, &dim);
        }
    });
    let tensor = msg(|t| {
        int_field(t, 1, FLOAT);
        bytes_field(t, 2, &shape);
    });
    let ty = msg(|t| bytes_field(t, 1, &tensor));
    msg(|v| {
        bytes_field(v, 1, name.as_bytes());
        bytes_field(v, 2, &ty);
    })
}

fn initializer(name: &str, dims: &[i64], values: &[f32]) -> Vec<u8> {
    msg(|t| {
        for d in dims {
            int_field(t, 1, *d);
        }
        int_field(t, 2, FLOAT);
        bytes_field(t, 8, name.as_bytes());
        let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        bytes_field(t, 9, &raw);
    })
}

fn node(op: &str, inputs: &[&str], output: &str, attrs: &[Vec<u8>]) -> Vec<u8> {
    msg(|n| {
        for i in inputs {
            bytes_field(n, 1, i.as_bytes());
        }
        bytes_field(n, 2, output.as_bytes());
        bytes_field(n, 3, output.as_bytes());
        bytes_field(n, 4, op.as_bytes());
        for a in attrs {
            bytes_field(n, 5, a);
        }
    })
}

fn int_attr(name: &str, v: i64) -> Vec<u8> {
    msg(|a| {
        bytes_field(a, 1, name.as_bytes());
        int_field(a, 3, v);
        int_field(a, 20, 2); // INT
    })
}

fn ints_attr(name: &str, v: &[i64]) -> Vec<u8> {
    msg(|a| {
        bytes_field(a, 1, name.as_bytes());
        for x in v {
            int_field(a, 8, *x);
        }
        int_field(a, 20, 7); // INTS
    })
}

/// A model of `joint_names` (metadata as `transdexnet.export` writes it)
/// whose every output is `weight × (sum of the channel means) + bias`.
pub fn joint_model(joint_names: &[&str], weight: f32, bias: f32) -> Vec<u8> {
    let n = joint_names.len() as i64;
    let graph = msg(|g| {
        bytes_field(
            g,
            1,
            &node(
                "ReduceMean",
                &["image"],
                "means",
                &[ints_attr("axes", &[2, 3]), int_attr("keepdims", 1)],
            ),
        );
        bytes_field(
            g,
            1,
            &node("Flatten", &["means"], "flat", &[int_attr("axis", 1)]),
        );
        bytes_field(g, 1, &node("MatMul", &["flat", "w"], "scaled", &[]));
        bytes_field(g, 1, &node("Add", &["scaled", "b"], "joints", &[]));
        bytes_field(g, 2, b"fixture");
        bytes_field(
            g,
            5,
            &initializer("w", &[3, n], &vec![weight; 3 * n as usize]),
        );
        bytes_field(g, 5, &initializer("b", &[n], &vec![bias; n as usize]));
        bytes_field(
            g,
            11,
            &value_info("image", &[None, Some(3), Some(224), Some(224)]),
        );
        bytes_field(g, 12, &value_info("joints", &[None, Some(n)]));
    });
    msg(|m| {
        int_field(m, 1, 8); // IR version 8
        bytes_field(m, 2, b"teleopd-tests");
        bytes_field(m, 7, &graph);
        let opset = msg(|o| {
            bytes_field(o, 1, b"");
            int_field(o, 2, 13);
        });
        bytes_field(m, 8, &opset);
        for (k, v) in [
            ("transdexnet.joint_names", joint_names.join(",")),
            ("transdexnet.units", "rad".to_string()),
        ] {
            let entry = msg(|e| {
                bytes_field(e, 1, k.as_bytes());
                bytes_field(e, 2, v.as_bytes());
            });
            bytes_field(m, 14, &entry);
        }
    })
}
