use super::*;

#[test]
fn bt601_limited_range_has_its_known_values() {
    // Limited range: black at Y 16, white at Y 235, grey axis at Cb = Cr = 128.
    assert_eq!(bt601_limited_rgb(16, 128, 128), [0, 0, 0]);
    assert_eq!(bt601_limited_rgb(235, 128, 128), [255, 255, 255]);
    assert_eq!(bt601_limited_rgb(126, 128, 128), [128, 128, 128]);
    // Footroom and headroom clip, never wrap.
    assert_eq!(bt601_limited_rgb(0, 128, 128), [0, 0, 0]);
    assert_eq!(bt601_limited_rgb(255, 128, 128), [255, 255, 255]);
    // BT.601's primaries (Y'CbCr of 100 % red, green, blue).
    let near = |a: [u8; 3], b: [u8; 3]| a.iter().zip(b).all(|(&a, b)| a.abs_diff(b) <= 2);
    assert!(near(bt601_limited_rgb(81, 90, 240), [255, 0, 0]));
    assert!(near(bt601_limited_rgb(145, 54, 34), [0, 255, 0]));
    assert!(near(bt601_limited_rgb(41, 240, 110), [0, 0, 255]));
}

#[test]
fn a_yuyv_frame_converts_row_by_row_past_its_stride_padding() {
    // 4×2 pixels, 12 bytes a row (4 bytes of padding the driver added).
    let (w, h, stride) = (4u32, 2u32, 12u32);
    let mut src = vec![0xAAu8; (stride * h) as usize];
    // Row 0: black, white | red pair. Row 1: grey pair | blue pair.
    src[..8].copy_from_slice(&[16, 128, 235, 128, 81, 90, 81, 240]);
    src[12..20].copy_from_slice(&[126, 128, 126, 128, 41, 240, 41, 110]);
    let mut out = vec![0u8; (w * h * 3) as usize];
    yuyv_to_rgb8(&src, w, h, stride, &mut out).unwrap();
    let px = |x: usize, y: usize| {
        [
            out[(y * 4 + x) * 3],
            out[(y * 4 + x) * 3 + 1],
            out[(y * 4 + x) * 3 + 2],
        ]
    };
    assert_eq!(px(0, 0), [0, 0, 0]);
    assert_eq!(px(1, 0), [255, 255, 255]);
    // The pair shares its chroma: both pixels red.
    assert_eq!(px(2, 0), bt601_limited_rgb(81, 90, 240));
    assert_eq!(px(3, 0), bt601_limited_rgb(81, 90, 240));
    assert_eq!(px(0, 1), [128, 128, 128]);
    assert_eq!(px(1, 1), [128, 128, 128]);
    assert_eq!(px(3, 1), bt601_limited_rgb(41, 240, 110));
    // The last row needs no padding after it.
    let tight = &src[..(stride + w * 2) as usize];
    let mut again = vec![0u8; out.len()];
    yuyv_to_rgb8(tight, w, h, stride, &mut again).unwrap();
    assert_eq!(again, out);
}

#[test]
fn bad_yuyv_layouts_are_named() {
    let mut out = vec![0u8; 4 * 2 * 3];
    let e = yuyv_to_rgb8(&[0; 15], 4, 2, 8, &mut out).unwrap_err();
    assert_eq!(
        e,
        FrameError::ShortYuyv {
            got: 15,
            want: 16,
            width: 4,
            height: 2,
            stride: 8
        }
    );
    assert!(e.to_string().contains("15 bytes, 16 needed"), "{e}");
    let mut out3 = vec![0u8; 3 * 2 * 3];
    assert!(matches!(
        yuyv_to_rgb8(&[0; 64], 3, 2, 6, &mut out3),
        Err(FrameError::BadYuyvLayout { .. })
    ));
    assert!(matches!(
        yuyv_to_rgb8(&[0; 64], 4, 2, 6, &mut out),
        Err(FrameError::BadYuyvLayout { .. })
    ));
}

fn req(width: u32, height: u32, rate_hz: f64, format: FormatPreference) -> Request {
    Request {
        width,
        height,
        rate_hz,
        format,
    }
}

fn frac(num: u32, den: u32) -> Interval {
    Interval { num, den }
}

fn mode(fourcc: FourCc, width: u32, height: u32, fps: &[u32]) -> ModeOffer {
    ModeOffer {
        fourcc,
        width,
        height,
        intervals: fps
            .iter()
            .map(|&f| IntervalOffer::Discrete(frac(1, f)))
            .collect(),
    }
}

/// A typical USB 2.0 webcam: YUYV up to 640×480 at 30, 720p at 10 (the
/// bus's bandwidth), MJPEG at 30 for every size; and an H.264 stream.
fn webcam() -> Vec<ModeOffer> {
    vec![
        mode(FourCc::YUYV, 640, 480, &[30, 15]),
        mode(FourCc::YUYV, 1280, 720, &[10, 5]),
        mode(FourCc::MJPG, 640, 480, &[30, 15]),
        mode(FourCc::MJPG, 1280, 720, &[30, 15]),
        mode(FourCc(*b"H264"), 1280, 720, &[30]),
    ]
}

#[test]
fn negotiation_prefers_the_asked_size_then_rate_then_yuyv() {
    let auto = FormatPreference::Auto;
    // Both formats reach 640×480 at 30: YUYV (no decode).
    let c = choose(&webcam(), &req(640, 480, 30.0, auto)).unwrap();
    assert_eq!(
        (c.fourcc, c.encoding, c.width, c.height, c.interval),
        (FourCc::YUYV, Encoding::Yuyv, 640, 480, frac(1, 30))
    );
    // 720p at 30 only in MJPEG.
    let c = choose(&webcam(), &req(1280, 720, 30.0, auto)).unwrap();
    assert_eq!(
        (c.fourcc, c.width, c.interval),
        (FourCc::MJPG, 1280, frac(1, 30))
    );
    // 720p at 10: YUYV reaches it.
    let c = choose(&webcam(), &req(1280, 720, 10.0, auto)).unwrap();
    assert_eq!((c.fourcc, c.interval), (FourCc::YUYV, frac(1, 10)));
    // Asked for YUYV: YUYV at the size, at the nearest rate it has.
    let c = choose(&webcam(), &req(1280, 720, 30.0, FormatPreference::Yuyv)).unwrap();
    assert_eq!(
        (c.fourcc, c.width, c.interval),
        (FourCc::YUYV, 1280, frac(1, 10))
    );
    let c = choose(&webcam(), &req(640, 480, 30.0, FormatPreference::Mjpeg)).unwrap();
    assert_eq!((c.fourcc, c.width), (FourCc::MJPG, 640));
    // No exact size: the nearest (|Δw| + |Δh|: 280 against 600).
    let c = choose(&webcam(), &req(800, 600, 30.0, auto)).unwrap();
    assert_eq!((c.width, c.height), (640, 480));
}

#[test]
fn negotiation_handles_stepwise_offers_and_unlisted_rates() {
    // vivid-like: any size in steps, any interval from 1/60 to 1/1.
    let sizes = SizeOffer::Stepwise {
        min_width: 16,
        max_width: 1920,
        step_width: 8,
        min_height: 16,
        max_height: 1080,
        step_height: 8,
    };
    assert_eq!(sizes.fit(640, 480), (640, 480));
    assert_eq!(sizes.fit(643, 5000), (640, 1080));
    assert_eq!(sizes.fit(645, 1), (648, 16));
    let (width, height) = sizes.fit(1280, 720);
    let stepwise = ModeOffer {
        fourcc: FourCc::YUYV,
        width,
        height,
        intervals: vec![IntervalOffer::Stepwise {
            min: frac(1, 60),
            max: frac(1, 1),
        }],
    };
    let r = req(1280, 720, 30.0, FormatPreference::Auto);
    assert_eq!(
        choose(std::slice::from_ref(&stepwise), &r)
            .unwrap()
            .interval,
        frac(1, 30)
    );
    let fast = req(1280, 720, 120.0, FormatPreference::Auto);
    assert_eq!(choose(&[stepwise], &fast).unwrap().interval, frac(1, 60));

    // NTSC rates: 29.97 is the nearest to 30.
    let ntsc = ModeOffer {
        fourcc: FourCc::MJPG,
        width: 1280,
        height: 720,
        intervals: vec![
            IntervalOffer::Discrete(frac(1001, 30000)),
            IntervalOffer::Discrete(frac(1, 15)),
        ],
    };
    assert_eq!(choose(&[ntsc], &r).unwrap().interval, frac(1001, 30000));

    // No intervals enumerated: the asked rate is what is set.
    let silent = mode(FourCc::YUYV, 1280, 720, &[]);
    assert_eq!(choose(&[silent], &r).unwrap().interval, frac(1, 30));
}

#[test]
fn a_device_without_yuyv_or_mjpeg_is_named() {
    let offers = [
        mode(FourCc(*b"GREY"), 640, 480, &[30]),
        mode(FourCc(*b"H264"), 640, 480, &[30]),
        mode(FourCc(*b"H264"), 1280, 720, &[30]),
    ];
    let e = choose(&offers, &req(640, 480, 30.0, FormatPreference::Auto)).unwrap_err();
    assert_eq!(
        e.to_string(),
        "offers no YUYV or MJPEG format (it offers: GREY, H264); the stage converts YUYV and MJPEG"
    );
    let e = choose(
        &webcam()[..2],
        &req(640, 480, 30.0, FormatPreference::Mjpeg),
    )
    .unwrap_err();
    assert!(
        e.to_string()
            .starts_with("offers no MJPEG format (it offers: YUYV)"),
        "{e}"
    );
    assert!(
        choose(&[], &req(640, 480, 30.0, FormatPreference::Auto))
            .unwrap_err()
            .to_string()
            .contains("it offers: nothing")
    );
}

#[test]
fn intervals_are_rates_as_fractions() {
    assert_eq!(Interval::of_rate(30.0), frac(1, 30));
    assert_eq!(Interval::of_rate(29.97), frac(100, 2997));
    assert_eq!(Interval::of_rate(12.5), frac(2, 25));
    assert_eq!(frac(1, 30).ns(), 33_333_333);
    assert!((frac(1001, 30000).fps() - 29.97).abs() < 0.001);
    assert_eq!(frac(0, 30).fps(), 0.0);
    assert_eq!(frac(1, 0).ns(), 0);
    assert_eq!(FourCc(*b"MJPG").to_string(), "MJPG");
    assert_eq!(FourCc([b'Y', 0, 0xFF, b'V']).to_string(), "Y??V");
}

#[test]
fn driver_timestamps_are_monotonic_nanoseconds_or_none() {
    let now = 5_000_000_000_000;
    // sec and µs of CLOCK_MONOTONIC: the project's time base.
    assert_eq!(
        capture_time_ns(TIMESTAMP_MONOTONIC | 0x1, 4_999, 250_000, now),
        Some(4_999_250_000_000)
    );
    assert_eq!(
        capture_time_ns(TIMESTAMP_MONOTONIC, 5_000, 0, now),
        Some(now)
    );
    // Copied or unknown clocks, zero, the future and nonsense: None.
    assert_eq!(capture_time_ns(0x4000, 4_999, 0, now), None);
    assert_eq!(capture_time_ns(0, 4_999, 0, now), None);
    assert_eq!(capture_time_ns(TIMESTAMP_MONOTONIC, 0, 0, now), None);
    // A stamp ahead of the dequeue (vivid's end-of-frame stamps): now.
    assert_eq!(
        capture_time_ns(TIMESTAMP_MONOTONIC, 5_000, 40_000, now),
        Some(now)
    );
    assert_eq!(capture_time_ns(TIMESTAMP_MONOTONIC, 5_001, 1, now), None);
    assert_eq!(capture_time_ns(TIMESTAMP_MONOTONIC, -1, 0, now), None);
    assert_eq!(
        capture_time_ns(TIMESTAMP_MONOTONIC, 1, 1_000_000, now),
        None
    );
    assert_eq!(
        capture_time_ns(TIMESTAMP_MONOTONIC, i64::MAX, 0, u64::MAX),
        None
    );
}

#[test]
fn sequences_become_frame_indices_with_the_drops_counted() {
    let mut t = SequenceTracker::default();
    let got: Vec<_> = [5u32, 6, 7, 9, 12].iter().map(|&s| t.next(s)).collect();
    assert_eq!(got, [(0, 0), (1, 0), (2, 0), (4, 1), (7, 2)]);
    // A reopened device starts its sequence again; the index goes on.
    t.restart();
    assert_eq!(t.next(0), (8, 0));
    assert_eq!(t.next(1), (9, 0));
    // Over the 32-bit wrap.
    let mut w = SequenceTracker::default();
    assert_eq!(w.next(u32::MAX - 1), (0, 0));
    assert_eq!(w.next(u32::MAX), (1, 0));
    assert_eq!(w.next(0), (2, 0));
    assert_eq!(w.next(2), (4, 1));
    // A sequence that goes back is not billions of drops.
    assert_eq!(w.next(1), (5, 0));
}

/// A 32×16 JPEG, left half red, right half blue, with the standard
/// (Annex K) Huffman tables.
fn red_blue_jpeg() -> Vec<u8> {
    let (w, h) = (32usize, 16usize);
    let rgb: Vec<u8> = (0..w * h)
        .flat_map(|i| {
            if i % w < w / 2 {
                [200, 40, 40]
            } else {
                [40, 40, 200]
            }
        })
        .collect();
    let mut out = Vec::new();
    let e = jpeg_encoder::Encoder::new(&mut out, 90);
    e.encode(&rgb, w as u16, h as u16, jpeg_encoder::ColorType::Rgb)
        .unwrap();
    out
}

/// The same JPEG without its DHT segments (what many UVC cameras send).
fn without_dht(jpeg: &[u8]) -> Vec<u8> {
    let mut out = jpeg[..2].to_vec();
    let mut i = 2;
    loop {
        let marker = jpeg[i + 1];
        if marker == 0xDA {
            out.extend_from_slice(&jpeg[i..]);
            return out;
        }
        let len = u16::from_be_bytes([jpeg[i + 2], jpeg[i + 3]]) as usize;
        if marker != 0xC4 {
            out.extend_from_slice(&jpeg[i..i + 2 + len]);
        }
        i += 2 + len;
    }
}

#[test]
fn mjpeg_frames_decode_with_or_without_huffman_tables() {
    let jpeg = red_blue_jpeg();
    assert_eq!(has_huffman_tables(&jpeg), Some(true));
    let mut d = MjpegDecoder::default();
    let mut out = vec![0u8; 32 * 16 * 3];
    d.decode(&jpeg, 32, 16, &mut out).unwrap();
    let px = |o: &[u8], x: usize, y: usize| {
        [
            o[(y * 32 + x) * 3],
            o[(y * 32 + x) * 3 + 1],
            o[(y * 32 + x) * 3 + 2],
        ]
    };
    let near = |a: [u8; 3], b: [u8; 3]| a.iter().zip(b).all(|(&a, b)| a.abs_diff(b) <= 12);
    assert!(near(px(&out, 4, 8), [200, 40, 40]), "{:?}", px(&out, 4, 8));
    assert!(
        near(px(&out, 27, 8), [40, 40, 200]),
        "{:?}",
        px(&out, 27, 8)
    );

    let bare = without_dht(&jpeg);
    assert!(bare.len() < jpeg.len());
    assert_eq!(has_huffman_tables(&bare), Some(false));
    // Without the AVI1 marker the decoder has no tables to decode it with.
    let mut plain = zune_jpeg::JpegDecoder::new(bare.as_slice());
    assert!(
        plain.decode().is_err(),
        "a bare frame needs the standard tables"
    );
    let mut again = vec![0u8; out.len()];
    d.decode(&bare, 32, 16, &mut again).unwrap();
    assert_eq!(
        again, out,
        "the standard tables are the ones the encoder used"
    );
}

#[test]
fn corrupt_mjpeg_frames_are_errors() {
    let jpeg = red_blue_jpeg();
    let mut d = MjpegDecoder::default();
    let mut out = vec![0u8; 32 * 16 * 3];
    // Cut inside the scan: strict decoding refuses it.
    let e = d
        .decode(&jpeg[..jpeg.len() * 2 / 3], 32, 16, &mut out)
        .unwrap_err();
    assert!(matches!(e, FrameError::CorruptJpeg(_)), "{e}");
    // Not a JPEG at all (a USB transfer of zeros), or empty.
    let e = d.decode(&[0u8; 1000], 32, 16, &mut out).unwrap_err();
    assert!(e.to_string().starts_with("corrupt MJPEG frame"), "{e}");
    assert!(d.decode(&[], 32, 16, &mut out).is_err());
    // Cut in its headers.
    assert!(d.decode(&jpeg[..30], 32, 16, &mut out).is_err());
    // A frame of another size than the stream's.
    let mut big = vec![0u8; 64 * 16 * 3];
    let e = d.decode(&jpeg, 64, 16, &mut big).unwrap_err();
    assert_eq!(
        e,
        FrameError::JpegSize {
            got_width: 32,
            got_height: 16,
            width: 64,
            height: 16
        }
    );
}

#[test]
fn a_camera_is_stalled_after_a_second_or_ten_intervals() {
    assert_eq!(stall_after_ms(None, frac(1, 30)), 1000);
    assert_eq!(stall_after_ms(None, frac(1, 5)), 2000);
    assert_eq!(stall_after_ms(Some(300), frac(1, 5)), 300);
}
