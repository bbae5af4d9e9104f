//! Read-back: copies of render targets into mappable buffers, and mapping them once the GPU is done.

use std::sync::mpsc;

use super::Renderer;
use crate::sensors::camera::CameraError;

/// wgpu's required row alignment for texture→buffer copies.
const COPY_ROW_ALIGN: u32 = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;

/// A recorded copy of a target into a mappable buffer.
pub(super) struct Readback {
    pub buffer: wgpu::Buffer,
    /// Bytes per row in `buffer` (padded to [`COPY_ROW_ALIGN`]).
    pub row_bytes: u32,
    /// Bytes per texel.
    pub texel: u32,
}

/// Bytes per row of a `width`-texel row in a texture→buffer copy (padded to wgpu's alignment).
pub(super) fn padded_row_bytes(width: u32, texel: u32) -> u32 {
    (width * texel).div_ceil(COPY_ROW_ALIGN) * COPY_ROW_ALIGN
}

/// Records a copy of the top-left `width × height` texels (`texel` bytes each) of `tex` into `buf`; returns
/// the padded row size.
pub(super) fn copy_to_buffer(
    encoder: &mut wgpu::CommandEncoder,
    tex: &wgpu::Texture,
    buf: &wgpu::Buffer,
    width: u32,
    height: u32,
    texel: u32,
) -> u32 {
    let row_bytes = padded_row_bytes(width, texel);
    encoder.copy_texture_to_buffer(
        tex.as_image_copy(),
        wgpu::TexelCopyBufferInfo {
            buffer: buf,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(row_bytes),
                rows_per_image: Some(height),
            },
        },
        wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
    );
    row_bytes
}

impl Renderer {
    /// Records a copy of a `texel`-byte-per-texel target into a new mappable buffer.
    pub(super) fn readback(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        tex: &wgpu::Texture,
        width: u32,
        height: u32,
        texel: u32,
    ) -> Readback {
        let buffer = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: padded_row_bytes(width, texel) as u64 * height as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let row_bytes = copy_to_buffer(encoder, tex, &buffer, width, height, texel);
        Readback {
            buffer,
            row_bytes,
            texel,
        }
    }

    /// Waits for the GPU and maps the first `bytes` of a read-back buffer (unmap it when done with the view).
    pub(super) fn map_read(
        &self,
        buf: &wgpu::Buffer,
        bytes: u64,
    ) -> Result<wgpu::BufferView, CameraError> {
        let (tx, rx) = mpsc::channel();
        buf.map_async(wgpu::MapMode::Read, ..bytes, move |r| {
            let _ = tx.send(r);
        });
        self.device.poll(wgpu::PollType::Wait {
            submission_index: None,
            timeout: None,
        })?;
        rx.recv()??;
        Ok(buf.get_mapped_range(..bytes)?)
    }

    /// Maps a read-back buffer of a `width × height` target and strips the row padding.
    pub(super) fn map_plane(
        &self,
        rb: &Readback,
        width: u32,
        height: u32,
    ) -> Result<Vec<u8>, CameraError> {
        let view = self.map_read(&rb.buffer, rb.buffer.size())?;
        let tight = (width * rb.texel) as usize;
        let mut out = Vec::with_capacity(tight * height as usize);
        for row in view.chunks_exact(rb.row_bytes as usize) {
            out.extend_from_slice(&row[..tight]);
        }
        drop(view);
        rb.buffer.unmap();
        Ok(out)
    }
}
