//! Textures: the renderer's render targets, and the scene's sRGB base-colour textures with their mip chains
//! (2×2 box filter in linear light).

use super::Renderer;
use crate::scene::Texture;

impl Renderer {
    /// A single-level 2-D texture of `width × height` texels.
    pub(super) fn target(
        &self,
        label: &str,
        width: u32,
        height: u32,
        format: wgpu::TextureFormat,
        usage: wgpu::TextureUsages,
    ) -> wgpu::Texture {
        self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some(label),
            size: wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage,
            view_formats: &[],
        })
    }

    /// Uploads one scene texture (sRGB, full mip chain); an empty texture becomes an unwritten 1×1.
    pub(super) fn upload_texture(&self, t: &Texture) -> wgpu::TextureView {
        let (w, h) = (t.width.max(1), t.height.max(1));
        let tex = self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some(&t.name),
            size: wgpu::Extent3d {
                width: w,
                height: h,
                depth_or_array_layers: 1,
            },
            mip_level_count: mip_count(w, h),
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba8UnormSrgb,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        write_rgba8_mips(&self.queue, &tex, t.width, t.height, &t.rgba8);
        tex.create_view(&Default::default())
    }
}

fn mip_count(width: u32, height: u32) -> u32 {
    32 - width.max(height).max(1).leading_zeros()
}

/// The mean linear-light RGB of a texture's texels (its sRGB decoded per texel).
pub(super) fn mean_linear_rgb(t: &crate::scene::Texture) -> [f64; 3] {
    let mut sum = [0.0f64; 3];
    for px in t.rgba8.chunks_exact(4) {
        for c in 0..3 {
            sum[c] += srgb_to_linear(px[c]) as f64;
        }
    }
    let n = (t.rgba8.len() / 4).max(1) as f64;
    sum.map(|s| s / n)
}

pub(super) fn srgb_to_linear(c: u8) -> f32 {
    let c = c as f32 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

fn linear_to_srgb(l: f32) -> u8 {
    let c = if l <= 0.003_130_8 {
        l * 12.92
    } else {
        1.055 * l.powf(1.0 / 2.4) - 0.055
    };
    (c * 255.0).round().clamp(0.0, 255.0) as u8
}

/// The next mip level of a `w × h` RGBA8 sRGB level: each texel the mean of a 2×2 block (edge texels
/// repeated), colour averaged in linear light, alpha linearly.
fn next_mip(level: &[u8], w: u32, h: u32) -> Vec<u8> {
    let (nw, nh) = ((w / 2).max(1), (h / 2).max(1));
    let mut next = vec![0u8; (nw * nh * 4) as usize];
    for y in 0..nh {
        for x in 0..nw {
            for c in 0..4 {
                let mut acc = 0.0;
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let (sx, sy) = ((2 * x + dx).min(w - 1), (2 * y + dy).min(h - 1));
                    let v = level[((sy * w + sx) * 4 + c) as usize];
                    acc += if c == 3 {
                        v as f32 / 255.0
                    } else {
                        srgb_to_linear(v)
                    };
                }
                acc /= 4.0;
                next[((y * nw + x) * 4 + c) as usize] = if c == 3 {
                    (acc * 255.0).round() as u8
                } else {
                    linear_to_srgb(acc)
                };
            }
        }
    }
    next
}

/// Uploads an sRGB texture and its mip chain; does nothing when `rgba` is shorter than `width × height`.
pub(super) fn write_rgba8_mips(
    queue: &wgpu::Queue,
    tex: &wgpu::Texture,
    width: u32,
    height: u32,
    rgba: &[u8],
) {
    if width == 0 || height == 0 || rgba.len() < (width * height * 4) as usize {
        return;
    }
    let mut level: Vec<u8> = rgba[..(width * height * 4) as usize].to_vec();
    let (mut w, mut h) = (width, height);
    for mip in 0..tex.mip_level_count() {
        queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: tex,
                mip_level: mip,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            &level,
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(w * 4),
                rows_per_image: Some(h),
            },
            wgpu::Extent3d {
                width: w,
                height: h,
                depth_or_array_layers: 1,
            },
        );
        level = next_mip(&level, w, h);
        w = (w / 2).max(1);
        h = (h / 2).max(1);
    }
}
