//! Opening image files with bounded memory; a broken file is an error naming that file only.

use std::path::Path;

use crate::error::Error;

/// Decoding refuses images whose pixels would need more than this (about 16k x 16k RGBA).
pub const MAX_DECODE_BYTES: u64 = 1 << 30;

/// Decode an image file (format guessed from its content), refusing ones that would need more
/// than [`MAX_DECODE_BYTES`]. Errors are `Error::ImageFile` with the path.
pub fn open(path: &Path) -> Result<image::DynamicImage, Error> {
    let err = |reason: String| Error::ImageFile { path: path.to_path_buf(), reason };
    let mut reader = image::ImageReader::open(path)
        .map_err(|e| err(e.to_string()))?
        .with_guessed_format()
        .map_err(|e| err(e.to_string()))?;
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(MAX_DECODE_BYTES);
    reader.limits(limits);
    reader.decode().map_err(|e| err(e.to_string()))
}
