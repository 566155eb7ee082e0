//! `decode_gray_region`: the C shim `csrc/jpeg_region.c` (libjpeg-turbo's partial decompression)
//! behind a NumPy array, with the GIL released while it decodes.

use pyo3::prelude::*;

/// Whether this build decodes rectangles of JPEGs (built against libjpeg-turbo).
pub(crate) const AVAILABLE: bool = cfg!(jpeg_region);

#[cfg(jpeg_region)]
mod ffi {
    use std::ffi::c_char;
    extern "C" {
        pub fn cr_jpeg_size(
            buf: *const u8,
            len: usize,
            size: *mut i32,
            msg: *mut c_char,
            cap: usize,
        ) -> i32;
        pub fn cr_decode_gray_region(
            buf: *const u8,
            len: usize,
            out: *mut u8,
            stride: usize,
            rect: *mut i32,
            msg: *mut c_char,
            cap: usize,
        ) -> i32;
    }
}

/// The error for a shim status other than 0, with libjpeg's message.
#[cfg(jpeg_region)]
fn not_decodable(msg: &[u8]) -> PyErr {
    let end = msg.iter().position(|&b| b == 0).unwrap_or(msg.len());
    let why = String::from_utf8_lossy(&msg[..end]);
    crate::InputError::new_err(format!("jpeg: not decodable ({why})"))
}

/// Decode rows `[y0, y1)` and at least columns `[x0, x1)` of a JPEG as grey, the rectangle
/// clipped to the image. Returns `(band, (x0, y0, x1, y1), (width, height))`: `band` holds the
/// rows `y0..y1` at the image's full width, valid in the columns `x0..x1` returned (widened to
/// whole iMCUs), and the image is `width` x `height`.
#[cfg(jpeg_region)]
#[pyfunction]
#[allow(clippy::type_complexity)]
fn decode_gray_region<'py>(
    py: Python<'py>,
    jpeg: &[u8],
    rect: (i32, i32, i32, i32),
) -> PyResult<(
    Bound<'py, numpy::PyArray2<u8>>,
    (i32, i32, i32, i32),
    (i32, i32),
)> {
    use numpy::IntoPyArray;
    let mut msg = vec![0u8; 256];
    let mut size = [0i32; 2];
    // SAFETY: the shim reads `jpeg` within its length and writes size (2) and msg (its length).
    let st = unsafe {
        ffi::cr_jpeg_size(
            jpeg.as_ptr(),
            jpeg.len(),
            size.as_mut_ptr(),
            msg.as_mut_ptr().cast(),
            msg.len(),
        )
    };
    if st != 0 {
        return Err(not_decodable(&msg));
    }
    let [w, h] = size;
    let mut r = [rect.0.max(0), rect.1.max(0), rect.2.min(w), rect.3.min(h)];
    if r[2] <= r[0] || r[3] <= r[1] {
        return Err(crate::InputError::new_err(format!(
            "rect: {rect:?} holds no pixel of the {w} x {h} image"
        )));
    }
    let (rows, stride) = ((r[3] - r[1]) as usize, w as usize);
    let mut band = vec![0u8; rows * stride];
    let st = py.detach(|| {
        // SAFETY: `band` holds `rows` rows of `stride` bytes, which is what the shim writes for
        // a rectangle inside the image; it writes r (4) and msg (its length) besides.
        unsafe {
            ffi::cr_decode_gray_region(
                jpeg.as_ptr(),
                jpeg.len(),
                band.as_mut_ptr(),
                stride,
                r.as_mut_ptr(),
                msg.as_mut_ptr().cast(),
                msg.len(),
            )
        }
    });
    if st != 0 {
        return Err(not_decodable(&msg));
    }
    let band = numpy::ndarray::Array2::from_shape_vec((rows, stride), band).expect("shape");
    Ok((band.into_pyarray(py), (r[0], r[1], r[2], r[3]), (w, h)))
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("JPEG_REGION_DECODE", AVAILABLE)?;
    #[cfg(jpeg_region)]
    m.add_function(wrap_pyfunction!(decode_gray_region, m)?)?;
    Ok(())
}
