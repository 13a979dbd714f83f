use super::*;

fn png_bytes(w: u32, h: u32, color: png::ColorType, data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut e = png::Encoder::new(&mut out, w, h);
        e.set_color(color);
        e.set_depth(png::BitDepth::Eight);
        let mut wr = e.write_header().unwrap();
        wr.write_image_data(data).unwrap();
    }
    out
}

fn decode(bytes: &[u8]) -> Result<(ImageSize, Vec<u8>), ImageError> {
    let (mut scratch, mut out) = (Vec::new(), Vec::new());
    decode_rgb8(Path::new("f.img"), bytes, &mut scratch, &mut out).map(|s| (s, out))
}

#[test]
fn every_png_layout_decodes_to_packed_rgb8() {
    let rgb: Vec<u8> = (0..2 * 3 * 3).map(|i| (i * 10) as u8).collect();
    let (size, out) = decode(&png_bytes(2, 3, png::ColorType::Rgb, &rgb)).unwrap();
    assert_eq!(
        size,
        ImageSize {
            width: 2,
            height: 3
        }
    );
    assert_eq!(out, rgb);

    let rgba: Vec<u8> = rgb
        .chunks(3)
        .flat_map(|p| [p[0], p[1], p[2], 255])
        .collect();
    assert_eq!(
        decode(&png_bytes(2, 3, png::ColorType::Rgba, &rgba))
            .unwrap()
            .1,
        rgb
    );

    let gray = [0u8, 50, 100, 150, 200, 250];
    let expected: Vec<u8> = gray.iter().flat_map(|&g| [g, g, g]).collect();
    let (_, out) = decode(&png_bytes(3, 2, png::ColorType::Grayscale, &gray)).unwrap();
    assert_eq!(out, expected);

    let ga: Vec<u8> = gray.iter().flat_map(|&g| [g, 7]).collect();
    let (_, out) = decode(&png_bytes(3, 2, png::ColorType::GrayscaleAlpha, &ga)).unwrap();
    assert_eq!(out, expected);
}

#[test]
fn a_jpeg_decodes_to_its_colours() {
    let bytes = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/red_blue_32x16.jpg"
    ))
    .unwrap();
    let (size, out) = decode(&bytes).unwrap();
    assert_eq!(
        size,
        ImageSize {
            width: 32,
            height: 16
        }
    );
    assert_eq!(out.len(), 32 * 16 * 3);
    let px = |x: usize, y: usize| &out[(y * 32 + x) * 3..][..3];
    let near = |a: &[u8], b: [u8; 3]| a.iter().zip(b).all(|(&a, b)| a.abs_diff(b) <= 10);
    assert!(near(px(4, 8), [200, 40, 40]), "{:?}", px(4, 8));
    assert!(near(px(27, 8), [40, 40, 200]), "{:?}", px(27, 8));
    assert_eq!(probe(Path::new("f.jpg"), &bytes).unwrap(), size);
}

#[test]
fn bad_images_are_named_errors() {
    let p = Path::new("/frames/0007.png");
    let (mut s, mut o) = (Vec::new(), Vec::new());
    let e = decode_rgb8(p, b"GIF89a....", &mut s, &mut o).unwrap_err();
    assert!(matches!(e, ImageError::UnknownFormat { .. }));
    assert!(
        e.to_string()
            .starts_with("/frames/0007.png: not a PNG or JPEG"),
        "{e}"
    );
    assert!(decode_rgb8(p, b"", &mut s, &mut o).is_err());

    // Truncated in the middle of its pixel data.
    let good = png_bytes(64, 64, png::ColorType::Rgb, &vec![9u8; 64 * 64 * 3]);
    let e = decode_rgb8(p, &good[..good.len() / 2], &mut s, &mut o).unwrap_err();
    assert!(
        e.to_string().contains("/frames/0007.png: corrupt PNG"),
        "{e}"
    );

    // A header claiming 100 000 × 1 pixels: refused before any allocation.
    let mut huge = png_bytes(1, 1, png::ColorType::Rgb, &[1, 2, 3]);
    huge[16..20].copy_from_slice(&100_000u32.to_be_bytes());
    assert!(decode_rgb8(p, &huge, &mut s, &mut o).is_err());

    // A JPEG cut after its first bytes.
    let jpeg = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/red_blue_32x16.jpg"
    ))
    .unwrap();
    let e = decode_rgb8(Path::new("x.jpg"), &jpeg[..40], &mut s, &mut o).unwrap_err();
    assert!(e.to_string().contains("x.jpg: corrupt JPEG"), "{e}");
}

#[test]
fn a_folder_lists_its_images_in_name_order() {
    let d = tempfile::tempdir().unwrap();
    for name in ["b.png", "a.JPG", "c.jpeg", "notes.txt", "z.gif"] {
        std::fs::write(d.path().join(name), b"x").unwrap();
    }
    std::fs::create_dir(d.path().join("d.png")).unwrap();
    let f = ImageFolder::open(d.path()).unwrap();
    let names: Vec<_> = f
        .files()
        .iter()
        .map(|p| p.file_name().unwrap().to_str().unwrap())
        .collect();
    assert_eq!(names, ["a.JPG", "b.png", "c.jpeg"]);

    let empty = tempfile::tempdir().unwrap();
    let e = ImageFolder::open(empty.path()).unwrap_err();
    assert!(e.to_string().contains("no PNG or JPEG files"), "{e}");
    let e = ImageFolder::open(&empty.path().join("missing")).unwrap_err();
    assert!(e.to_string().starts_with("image folder "), "{e}");
}

#[test]
fn the_reader_reads_files_and_names_unreadable_ones() {
    let d = tempfile::tempdir().unwrap();
    let rgb = vec![5u8; 4 * 2 * 3];
    let path = d.path().join("f.png");
    std::fs::write(&path, png_bytes(4, 2, png::ColorType::Rgb, &rgb)).unwrap();
    let mut r = ImageReader::default();
    let mut out = Vec::new();
    assert_eq!(
        r.read_rgb8(&path, &mut out).unwrap(),
        ImageSize {
            width: 4,
            height: 2
        }
    );
    assert_eq!(out, rgb);
    assert_eq!(r.probe(&path).unwrap().rgb8_len(), 24);
    let e = r
        .read_rgb8(&d.path().join("gone.png"), &mut out)
        .unwrap_err();
    assert!(e.to_string().contains("gone.png"), "{e}");
}

/// `jpeg` with an APP1 Exif segment giving `orientation` right after SOI
/// (`big_endian`: "MM" byte order, else "II").
fn with_exif(jpeg: &[u8], orientation: u16, big_endian: bool) -> Vec<u8> {
    let mut tiff = Vec::new();
    let w16 = |v: u16| {
        if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let w32 = |v: u32| {
        if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    tiff.extend(if big_endian { b"MM" } else { b"II" });
    tiff.extend(w16(42));
    tiff.extend(w32(8));
    tiff.extend(w16(2)); // two entries: an unrelated one, then orientation
    tiff.extend(w16(0x010f));
    tiff.extend(w16(2));
    tiff.extend(w32(1));
    tiff.extend(w32(0));
    tiff.extend(w16(0x0112));
    tiff.extend(w16(3));
    tiff.extend(w32(1));
    tiff.extend(w16(orientation));
    tiff.extend([0, 0]);
    tiff.extend(w32(0));
    let mut seg = b"Exif\0\0".to_vec();
    seg.extend(tiff);
    let mut out = vec![0xff, 0xd8, 0xff, 0xe1];
    out.extend(((seg.len() + 2) as u16).to_be_bytes());
    out.extend(seg);
    out.extend(&jpeg[2..]);
    out
}

/// Was a defect: a phone photo's EXIF orientation was ignored, so a folder of
/// portrait photos was read sideways (OpenCV's imread, what MediaPipe's users
/// read with, turns them). The red left half of the test image ends up on
/// top (6: turned 90° clockwise), at the bottom (8), on the right (3, 2).
#[test]
fn a_jpegs_exif_orientation_is_applied() {
    let jpeg = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/red_blue_32x16.jpg"
    ))
    .unwrap();
    let red = |p: &[u8]| p[0] > 150 && p[2] < 100;
    let blue = |p: &[u8]| p[2] > 150 && p[0] < 100;
    for (orientation, big_endian, size, red_at, blue_at) in [
        (6, false, (16, 32), (8, 4), (8, 27)),
        (6, true, (16, 32), (8, 4), (8, 27)),
        (8, false, (16, 32), (8, 27), (8, 4)),
        (3, false, (32, 16), (27, 8), (4, 8)),
        (2, false, (32, 16), (27, 8), (4, 8)),
        (1, false, (32, 16), (4, 8), (27, 8)),
    ] {
        let bytes = with_exif(&jpeg, orientation, big_endian);
        assert_eq!(jpeg_orientation(&bytes), orientation as u8);
        let (s, out) = decode(&bytes).unwrap();
        assert_eq!((s.width, s.height), size, "orientation {orientation}");
        assert_eq!(probe(Path::new("f.jpg"), &bytes).unwrap(), s);
        let px = |x: usize, y: usize| &out[(y * s.width as usize + x) * 3..][..3];
        assert!(
            red(px(red_at.0, red_at.1)),
            "orientation {orientation}: {:?}",
            px(red_at.0, red_at.1)
        );
        assert!(blue(px(blue_at.0, blue_at.1)), "orientation {orientation}");
    }
    // No Exif, a crafted one (offsets past the end, a bad value): as stored.
    assert_eq!(jpeg_orientation(&jpeg), 1);
    assert_eq!(jpeg_orientation(&with_exif(&jpeg, 99, false)), 1);
    let mut cut = with_exif(&jpeg, 6, false);
    cut[16] = 0xff; // IFD offset far past the segment
    cut[17] = 0xff;
    assert_eq!(jpeg_orientation(&cut), 1);
    assert_eq!(jpeg_orientation(&[0xff, 0xd8, 0xff, 0xe1, 0xff, 0xff]), 1);
}
