//! Copying textures to mappable buffers with the row padding wgpu requires, and back to tight rows.

use super::RenderError;

/// Bytes per row rounded up to wgpu's copy alignment (256).
pub(super) fn padded_row(bytes_per_row: u32) -> u32 {
    let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    bytes_per_row.div_ceil(align) * align
}

/// A mappable buffer one texture (one aspect) is copied into, kept with its render target so that
/// every render reuses it: a fresh buffer per render is a fresh allocation the size of the atlas
/// (146 MB for one asset's 182 views), zeroed page by page.
pub(super) struct Readback {
    buffer: wgpu::Buffer,
    /// Bytes per row in the buffer: the texture's rows padded to wgpu's copy alignment.
    padded: u32,
    rows: u32,
}

impl Readback {
    pub fn for_texture(device: &wgpu::Device, texture: &wgpu::Texture, bytes_per_pixel: u32) -> Readback {
        let size = texture.size();
        let tight = size.width * bytes_per_pixel;
        let padded = padded_row(tight);
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: u64::from(padded) * u64::from(size.height),
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        Readback {
            buffer,
            padded,
            rows: size.height,
        }
    }

    /// Records a copy of the whole texture (one aspect) into the buffer.
    pub fn record(&self, encoder: &mut wgpu::CommandEncoder, texture: &wgpu::Texture, aspect: wgpu::TextureAspect) {
        let size = texture.size();
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &self.buffer,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(self.padded),
                    rows_per_image: Some(self.rows),
                },
            },
            wgpu::Extent3d {
                width: size.width,
                height: size.height,
                depth_or_array_layers: 1,
            },
        );
    }
}

/// Maps the buffers, waits for the submission that filled them, and hands each one's contents with
/// its row stride in bytes to `read`; the buffers are unmapped again for the next render.
pub(super) fn read_mapped<R>(
    device: &wgpu::Device,
    buffers: &[&Readback],
    filled_by: wgpu::SubmissionIndex,
    read: impl FnOnce(&[(&[u8], usize)]) -> R,
) -> Result<R, RenderError> {
    for b in buffers {
        b.buffer.slice(..).map_async(wgpu::MapMode::Read, |_| {});
    }
    device
        .poll(wgpu::PollType::Wait {
            submission_index: Some(filled_by),
            timeout: None,
        })
        .map_err(|e| RenderError::Readback(e.to_string()))?;
    let views = buffers
        .iter()
        .map(|b| {
            b.buffer
                .slice(..)
                .get_mapped_range()
                .map_err(|e| RenderError::Readback(e.to_string()))
        })
        .collect::<Result<Vec<_>, _>>();
    let result = views.map(|views| {
        let mapped: Vec<(&[u8], usize)> = views
            .iter()
            .zip(buffers)
            .map(|(view, b)| (&view[..], b.padded as usize))
            .collect();
        read(&mapped)
    });
    for b in buffers {
        b.buffer.unmap();
    }
    result
}
