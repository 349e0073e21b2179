//! Reading GPU buffers back to the host: map, await the mapping, hand the bytes to the
//! caller, unmap. Awaiting (rather than blocking) is what lets the same code run in a
//! browser, where map callbacks fire only when control returns to the event loop.

use futures_channel::oneshot;

use crate::error::{Error, Result};
use crate::gpu::GpuContext;

/// Map `buf[offset..offset+len]` for reading once `after` (the submission that last wrote
/// it) has run, and pass the bytes to `f`.
pub(crate) async fn map_read_with<T>(
    ctx: &GpuContext,
    buf: &wgpu::Buffer,
    (offset, len): (u64, u64),
    after: &wgpu::SubmissionIndex,
    context: &str,
    f: impl FnOnce(&[u8]) -> T,
) -> Result<T> {
    let slice = buf.slice(offset..offset + len);
    // A oneshot, not std mpsc: its receiver is a future, so waiting on it yields to the
    // browser's event loop instead of blocking it.
    let (tx, rx) = oneshot::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    if let Err(e) = ctx.settle(after, context) {
        // Drop the pending mapping, so that the buffer can be mapped again.
        buf.unmap();
        return Err(e);
    }
    match rx.await {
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
pub(crate) async fn map_read_into(
    ctx: &GpuContext,
    buf: &wgpu::Buffer,
    offset: u64,
    after: &wgpu::SubmissionIndex,
    dst: &mut [f32],
    context: &str,
) -> Result<()> {
    if dst.is_empty() {
        return Ok(());
    }
    let range = (offset, (dst.len() * 4) as u64);
    map_read_with(ctx, buf, range, after, context, |b| dst.copy_from_slice(bytemuck::cast_slice(b))).await
}
