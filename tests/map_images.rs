//! Memory bounds of the map-image decoder, measured by a counting global
//! allocator: a crafted PNG may cost what its bytes hold and what the
//! limits allow, never what its header or an embedded stream declares.

mod common;

use common::peak_bytes;
use spikemap::envs::racecar::mapfile::{decode_png, MAX_MAP_PIXELS};

/// A PNG of `w x h` 8-bit grey pixels: `extra` chunks after the header,
/// then one IDAT holding `pixels` (deflated) or, for `None`, an empty IDAT.
fn png_file(w: u32, h: u32, extra: &[([u8; 4], Vec<u8>)], pixels: Option<&[u8]>) -> Vec<u8> {
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, w, h);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().unwrap();
        for (kind, data) in extra {
            writer
                .write_chunk(png::chunk::ChunkType(*kind), data)
                .unwrap();
        }
        match pixels {
            Some(p) => writer.write_image_data(p).unwrap(),
            None => writer.write_chunk(png::chunk::IDAT, &[]).unwrap(),
        }
    }
    bytes
}

/// A zlib stream that inflates to `1 + 258 k` zero bytes in a few bits per
/// 258 (one fixed-Huffman deflate block: a literal 0, then `k` copies of
/// length 258 at distance 1).
fn zlib_zeros(k: usize) -> Vec<u8> {
    struct Bits {
        out: Vec<u8>,
        acc: u64,
        n: u32,
    }
    impl Bits {
        fn put(&mut self, value: u64, len: u32) {
            self.acc |= value << self.n;
            self.n += len;
            while self.n >= 8 {
                self.out.push(self.acc as u8);
                self.acc >>= 8;
                self.n -= 8;
            }
        }
        /// A Huffman code goes out most significant bit first.
        fn code(&mut self, code: u32, len: u32) {
            self.put((code.reverse_bits() >> (32 - len)) as u64, len);
        }
    }
    let mut b = Bits {
        out: vec![0x78, 0x01],
        acc: 0,
        n: 0,
    };
    b.put(1, 1); // final block
    b.put(1, 2); // fixed Huffman codes
    b.code(0x30, 8); // literal 0
    for _ in 0..k {
        b.code(0xC5, 8); // length symbol 285: 258 bytes
        b.code(0, 5); // distance symbol 0: 1 byte back
    }
    b.code(0, 7); // end of block
    b.put(0, 7);
    let total = 1 + 258 * k as u64;
    let adler = ((total % 65521) << 16) | 1;
    let mut out = b.out;
    out.extend_from_slice(&(adler as u32).to_be_bytes());
    out
}

#[test]
fn a_png_its_file_cannot_hold_allocates_nothing_for_its_pixels() {
    // 8000 x 8000 is within the pixel cap, but 64 MB of scanlines cannot
    // inflate from a header-only file of ~60 bytes.
    let file = png_file(8000, 8000, &[], None);
    assert!(file.len() < 100);
    let (result, peak) = peak_bytes(|| decode_png(&file));
    let e = result.unwrap_err();
    assert!(e.to_string().contains("more than its"), "{e}");
    assert!(peak < 1 << 20, "decoding allocated {peak} bytes");
}

#[test]
fn an_inflate_bomb_in_a_png_is_cut_off_by_the_decoder_limit() {
    // A 4 MB ICC profile chunk that inflates to 768 MiB: the decoder's
    // limit (4 bytes per allowed pixel, 256 MiB) stops it and drops the
    // profile; the 1 x 1 image itself decodes.
    let k = (768usize << 20) / 258;
    let mut iccp = b"bomb\0\0".to_vec();
    iccp.extend_from_slice(&zlib_zeros(k));
    let file = png_file(1, 1, &[(*b"iCCP", iccp)], Some(&[255]));
    let (result, peak) = peak_bytes(|| decode_png(&file));
    let image = result.unwrap();
    assert_eq!((image.width, image.height, image.pixels), (1, 1, vec![255]));
    // Besides the limited output, the decoder buffers the 5 MB chunk.
    let limit = MAX_MAP_PIXELS * 4;
    assert!(
        peak <= limit + (32 << 20),
        "decoding allocated {peak} bytes, over the {limit} byte limit"
    );
}
