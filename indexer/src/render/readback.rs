//! Copying textures to mappable buffers with the row padding wgpu requires, and back to tight rows.

use super::RenderError;

/// Bytes per row rounded up to wgpu's copy alignment (256).
pub(super) fn padded_row(bytes_per_row: u32) -> u32 {
    let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    bytes_per_row.div_ceil(align) * align
}

pub(super) struct Pending {
    pub buffer: wgpu::Buffer,
    pub padded: u32,
    pub tight: u32,
    pub rows: u32,
}

/// Records a copy of the whole texture (one aspect) into a new buffer.
pub(super) fn copy_out(
    device: &wgpu::Device,
    encoder: &mut wgpu::CommandEncoder,
    texture: &wgpu::Texture,
    aspect: wgpu::TextureAspect,
    bytes_per_pixel: u32,
) -> Pending {
    let size = texture.size();
    let tight = size.width * bytes_per_pixel;
    let padded = padded_row(tight);
    let buffer = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size: u64::from(padded) * u64::from(size.height),
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    encoder.copy_texture_to_buffer(
        wgpu::TexelCopyTextureInfo {
            texture,
            mip_level: 0,
            origin: wgpu::Origin3d::ZERO,
            aspect,
        },
        wgpu::TexelCopyBufferInfo {
            buffer: &buffer,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(padded),
                rows_per_image: Some(size.height),
            },
        },
        wgpu::Extent3d {
            width: size.width,
            height: size.height,
            depth_or_array_layers: 1,
        },
    );
    Pending {
        buffer,
        padded,
        tight,
        rows: size.height,
    }
}

/// Maps every pending buffer, waits once, and returns each as tight rows.
pub(super) fn finish(device: &wgpu::Device, pending: Vec<Pending>) -> Result<Vec<Vec<u8>>, RenderError> {
    for p in &pending {
        p.buffer.slice(..).map_async(wgpu::MapMode::Read, |_| {});
    }
    device
        .poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| RenderError::Readback(e.to_string()))?;
    pending
        .into_iter()
        .map(|p| {
            let view = p
                .buffer
                .slice(..)
                .get_mapped_range()
                .map_err(|e| RenderError::Readback(e.to_string()))?;
            let mut out = Vec::with_capacity((p.tight * p.rows) as usize);
            for row in view.chunks(p.padded as usize).take(p.rows as usize) {
                out.extend_from_slice(&row[..p.tight as usize]);
            }
            drop(view);
            p.buffer.unmap();
            Ok(out)
        })
        .collect()
}
