//! Criterion: steady-state per-frame retargeting cost on the real MediaPipe sequence.
//!
//! Every frame of `benches/data/human_hand_video.mediapipe.jsonl` is parsed and canonicalised
//! once, outside the timed loop. Each iteration solves ONE frame, in sequence order, warm-started
//! from the previous frame's solution (what a live 30–90 Hz stream costs); at the wrap the
//! retargeter is `reset()` so every pass is identical (one cold start per 621 frames).
//! Criterion's estimate is therefore the MEAN per-frame cost over the sequence; the per-frame
//! median / p95 / max are in `retarget_report`.
//!
//! `cargo bench -p teleopd-benches` (about 1–2 minutes on a 2-core box).

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use teleopd_benches::{Case, Hand, MODES, Sequence, real_sequence_path};
use teleopd_retarget::{HandPipeline, Mode, Retargeter};

fn load() -> (Sequence, Vec<Case>) {
    let seq = Sequence::load(&real_sequence_path()).expect("real landmark sequence");
    let cases = Case::shipped().expect("shipped hand specs");
    (seq, cases)
}

/// One frame per iteration, in order, reset at the wrap.
fn solve_in_order(r: &mut Retargeter, hands: &[Hand], next: &mut usize) -> f64 {
    if *next == 0 {
        r.reset();
    }
    let sol = r.solve(&hands[*next]).expect("solve");
    *next = (*next + 1) % hands.len();
    sol.q[0] + sol.residual_mm
}

fn retarget(c: &mut Criterion) {
    let (seq, cases) = load();
    let mut g = c.benchmark_group("retarget_frame");
    for case in &cases {
        for mode in MODES {
            let mut r = case.retargeter(mode, &seq.hands).expect("retargeter");
            let mut next = 0;
            g.bench_function(BenchmarkId::new(mode.as_str(), &case.label), |b| {
                b.iter(|| black_box(solve_in_order(&mut r, &seq.hands, &mut next)))
            });
        }
    }
    g.finish();
}

fn pipeline(c: &mut Criterion) {
    let (seq, cases) = load();
    let case = &cases[0];
    let mut p =
        HandPipeline::new(&case.spec, case.config(Mode::Vector), None, true).expect("pipeline");
    let fresh = p.clone();
    let mut next = 0;
    c.bench_function("pipeline_process/vector/shadow_right", |b| {
        b.iter(|| {
            if next == 0 {
                // The filters have state too: restart the whole pipeline at the wrap.
                p = fresh.clone();
            }
            let out = p.process(&seq.hands[next], seq.t[next]).expect("process");
            let v = out.command[0] + out.residual_mm;
            next = (next + 1) % seq.hands.len();
            black_box(v)
        })
    });
}

fn config() -> Criterion {
    Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3))
        .without_plots()
}

criterion_group! {
    name = benches;
    config = config();
    targets = retarget, pipeline
}
criterion_main!(benches);
