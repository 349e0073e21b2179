//! Reading GPU buffers back to the host: map, wait, hand the bytes to the caller, unmap.

use std::sync::mpsc;

use crate::error::{Error, Result};
use crate::gpu::GpuContext;

/// Map `buf[offset..offset+len]` for reading, wait for it, and pass the bytes to `f`.
pub(crate) fn map_read_with<T>(
    ctx: &GpuContext,
    buf: &wgpu::Buffer,
    offset: u64,
    len: u64,
    context: &str,
    f: impl FnOnce(&[u8]) -> T,
) -> Result<T> {
    let slice = buf.slice(offset..offset + len);
    let (tx, rx) = mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    ctx.wait(context)?;
    match rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(Error::Gpu { context: context.to_string(), message: format!("map failed: {e}") }),
        Err(_) => return Err(Error::DeviceLost { reason: format!("{context}: mapping never completed") }),
    }
    let out = match slice.get_mapped_range() {
        Ok(view) => Ok(f(&view)),
        Err(e) => Err(Error::Gpu { context: context.to_string(), message: e.to_string() }),
    };
    buf.unmap();
    out
}

/// Copy `buf[offset..]` into `dst` (no allocation on the hot path).
pub(crate) fn map_read_into(
    ctx: &GpuContext,
    buf: &wgpu::Buffer,
    offset: u64,
    dst: &mut [f32],
    context: &str,
) -> Result<()> {
    if dst.is_empty() {
        return Ok(());
    }
    map_read_with(ctx, buf, offset, (dst.len() * 4) as u64, context, |b| dst.copy_from_slice(bytemuck::cast_slice(b)))
}
