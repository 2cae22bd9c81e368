//! The wgpu renderer: one device and pipeline for many frames, the catalog's meshes uploaded
//! once, a scene prepared as a small instance buffer, and frames read back as RGB, depth (in
//! metres along the camera's forward axis) and an instance mask, all from one pass with three
//! render targets.

use roep_sim::world::Camera;
use roep_sim::{Catalog, Scene};
use std::sync::mpsc;
use std::time::Duration;

use crate::error::RenderError;
use crate::look::Look;
use crate::mesh::{Mesh, Vertex, V3};
use crate::models;

const NEAR: f32 = 0.05;
const FAR: f32 = 20.0;
const SHADER: &str = include_str!("shader.wgsl");
/// Readback waits at most this long for the device before reporting it as hung.
const READBACK_TIMEOUT: Duration = Duration::from_secs(60);

/// Which graphics API to render with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// Vulkan (lavapipe on a machine without a GPU), then GL through EGL.
    #[default]
    Auto,
    /// Vulkan only (lavapipe on a machine without a GPU).
    Vulkan,
    /// OpenGL ES through EGL only.
    Gl,
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(Backend::Auto),
            "vulkan" | "vk" => Ok(Backend::Vulkan),
            "gl" | "gles" | "egl" => Ok(Backend::Gl),
            other => Err(format!("unknown render backend `{other}`: expected auto, vulkan or gl")),
        }
    }
}

/// How to set up the renderer.
#[derive(Debug, Clone, Default)]
pub struct RenderOptions {
    /// The graphics API; the environment variable `ROEP_RENDER_BACKEND` (auto, vulkan, gl)
    /// overrides `Auto`.
    pub backend: Backend,
}

/// One rendered view.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Row-major RGB, 3 bytes per pixel, top row first.
    pub rgb: Vec<u8>,
    /// Metres along the camera's forward axis (the `z` of `Camera::project`).
    pub depth: Vec<f32>,
    /// Instance mask: scene object index + 1, 0 for the table, room and background.
    pub mask: Vec<u16>,
}

impl Frame {
    /// RGB of the pixel at column `x`, row `y` (from the top); panics outside the image or when RGB was not read back.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = 3 * (y * self.width + x) as usize;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
    /// Depth in metres at column `x`, row `y`; panics outside the image or when depth was not read back.
    pub fn depth_at(&self, x: u32, y: u32) -> f32 {
        self.depth[(y * self.width + x) as usize]
    }
    /// Pixels of each scene object (index `i` counts mask value `i + 1`).
    pub fn mask_counts(&self, n_objects: usize) -> Vec<u32> {
        count_ids(&self.mask, n_objects)
    }
}

pub(crate) fn count_ids(mask: &[u16], n: usize) -> Vec<u32> {
    let mut c = vec![0u32; n];
    for &m in mask {
        if m > 0 && (m as usize) <= n {
            c[m as usize - 1] += 1;
        }
    }
    c
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Globals {
    view_proj: [[f32; 4]; 4],
    eye: [f32; 4],
    forward: [f32; 4],
    light: [f32; 4],
    ambient: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Instance {
    /// Columns of the rotation, translation in `.w`.
    c: [[f32; 4]; 3],
    tint: [f32; 4],
    id: u32,
    _pad: [u32; 3],
}
const INSTANCE_SIZE: u64 = std::mem::size_of::<Instance>() as u64;

#[derive(Debug, Clone, Copy)]
struct MeshRange {
    first: u32,
    count: u32,
}

/// A scene ready to draw: one instance per room part and object.
pub struct PreparedScene {
    instances: wgpu::Buffer,
    /// (mesh, instance slot, scene object index) for every draw; room parts have no index.
    draws: Vec<(MeshRange, u64, Option<usize>)>,
    n_objects: usize,
    look: Look,
    /// Per object, a world-space box that holds its model: the alone atlas draws only the
    /// pixels it projects to.
    bounds: Vec<[V3; 2]>,
}

impl PreparedScene {
    /// Number of scene objects in the prepared scene (room parts not counted).
    pub fn object_count(&self) -> usize {
        self.n_objects
    }
    /// The light, room colours and object tints the scene was prepared with.
    pub fn look(&self) -> &Look {
        &self.look
    }
}

struct Targets {
    width: u32,
    height: u32,
    color: wgpu::Texture,
    depth_m: wgpu::Texture,
    id: wgpu::Texture,
    zbuf: wgpu::TextureView,
    color_view: wgpu::TextureView,
    depth_m_view: wgpu::TextureView,
    id_view: wgpu::TextureView,
    /// Readback buffers for colour (RGBA8), depth (f32 bits in R32U) and id (R32U).
    read: [wgpu::Buffer; 3],
    padded_row: u32,
}

/// Tiles of the image size, one per object, for rendering every object alone in one pass.
struct Atlas {
    tile_w: u32,
    tile_h: u32,
    cols: u32,
    tiles: u32,
    id: wgpu::Texture,
    id_view: wgpu::TextureView,
    zbuf: wgpu::TextureView,
    read: wgpu::Buffer,
    padded_row: u32,
    height: u32,
}

/// What to read back from a pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Reads {
    color: bool,
    depth: bool,
    id: bool,
}

/// The offscreen renderer.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipeline: wgpu::RenderPipeline,
    /// Writes only the instance id: the "alone" atlas.
    mask_pipeline: wgpu::RenderPipeline,
    globals: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    /// Per catalog object (by id index): its model and its contact shadow.
    object_meshes: Vec<MeshRange>,
    /// Per catalog object: (radius around its vertical axis, lowest z, highest z) of its model.
    object_extents: Vec<[f32; 3]>,
    shadow_meshes: Vec<MeshRange>,
    room: [MeshRange; 3],
    targets: Option<Targets>,
    atlas: Option<Atlas>,
    adapter: String,
    catalog_len: usize,
}

impl Renderer {
    /// Creates the device, pipeline and the meshes of every object in `catalog`.
    pub fn new(catalog: &Catalog, options: &RenderOptions) -> Result<Self, RenderError> {
        ensure_runtime_dir();
        let (device, queue, adapter) = open_device(options)?;
        let meshes = upload_meshes(&device, catalog)?;
        let pipelines = create_pipelines(&device, &adapter)?;
        Ok(Renderer {
            device,
            queue,
            pipeline: pipelines.scene,
            mask_pipeline: pipelines.mask,
            globals: pipelines.globals,
            bind_group: pipelines.bind_group,
            vertices: meshes.vertices,
            indices: meshes.indices,
            object_meshes: meshes.objects,
            object_extents: meshes.extents,
            shadow_meshes: meshes.shadows,
            room: meshes.room,
            targets: None,
            atlas: None,
            adapter,
            catalog_len: catalog.len(),
        })
    }

    /// The adapter in words, e.g. `llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan, llvmpipe)`.
    pub fn adapter(&self) -> &str {
        &self.adapter
    }

    /// Uploads a scene's instances with the default look.
    pub fn prepare(&self, scene: &Scene) -> Result<PreparedScene, RenderError> {
        self.prepare_with(scene, &Look::default())
    }

    /// Uploads a scene's instances; `look` sets light, room colours and object tints.
    pub fn prepare_with(&self, scene: &Scene, look: &Look) -> Result<PreparedScene, RenderError> {
        let mut inst = Vec::with_capacity(3 + scene.objects.len());
        let mut draws = Vec::with_capacity(3 + scene.objects.len());
        let tints = [look.table_tint, look.floor_tint, look.wall_tint];
        for (k, range) in self.room.iter().enumerate() {
            draws.push((*range, inst.len() as u64, None));
            inst.push(instance(0.0, 0.0, 0.0, 0.0, tints[k], 0));
        }
        let mut objects = Vec::with_capacity(scene.objects.len());
        let mut bounds = Vec::with_capacity(scene.objects.len());
        for (i, o) in scene.objects.iter().enumerate() {
            let idx = o.id.index();
            let range =
                *self.object_meshes.get(idx).ok_or(RenderError::UnknownObject { index: i, id: idx, catalog_len: self.catalog_len })?;
            if !(o.x.is_finite() && o.y.is_finite() && o.yaw.is_finite()) {
                return Err(RenderError::BadScene(format!("object {i} has a non-finite pose ({}, {}, yaw {})", o.x, o.y, o.yaw)));
            }
            // Shadows first (after the room), so every object draws over every shadow.
            draws.push((self.shadow_meshes[idx], inst.len() as u64, Some(i)));
            let mut sh = instance(o.x, o.y, roep_sim::world::TABLE_HEIGHT, o.yaw, [0.0; 3], 0);
            sh.tint[3] = 0.0;
            inst.push(sh);
            objects.push((range, i, o));
            let [r, z0, z1] = self.object_extents[idx];
            let z = roep_sim::world::TABLE_HEIGHT;
            bounds.push([[o.x - r, o.y - r, z + z0], [o.x + r, o.y + r, z + z1]]);
        }
        for (range, i, o) in objects {
            let tint = look.object_tints.get(i).copied().unwrap_or([1.0; 3]);
            draws.push((range, inst.len() as u64, Some(i)));
            inst.push(instance(o.x, o.y, roep_sim::world::TABLE_HEIGHT, o.yaw, tint, i as u32 + 1));
        }
        use wgpu::util::DeviceExt;
        let instances = self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("instances"),
            contents: bytemuck::cast_slice(&inst),
            usage: wgpu::BufferUsages::VERTEX,
        });
        Ok(PreparedScene { instances, draws, n_objects: scene.objects.len(), look: look.clone(), bounds })
    }

    /// RGB, depth and mask of `scene` seen from `camera`.
    pub fn render(&mut self, scene: &PreparedScene, camera: &Camera) -> Result<Frame, RenderError> {
        Ok(self.pass(scene, camera, Only::All, Reads { color: true, depth: true, id: true }, false)?.0)
    }

    /// The instance mask only.
    pub fn render_mask(&mut self, scene: &PreparedScene, camera: &Camera) -> Result<Vec<u16>, RenderError> {
        Ok(self.pass(scene, camera, Only::All, Reads { color: false, depth: false, id: true }, false)?.0.mask)
    }

    /// The mask (and RGB when `rgb`; never depth) and, per object, the pixels it covers when it
    /// stands alone on the table: all from one submission, the alone views drawn as tiles of an
    /// atlas, each only inside its object's projected bounds.
    pub fn render_with_alone(&mut self, scene: &PreparedScene, camera: &Camera, rgb: bool) -> Result<(Frame, Vec<u32>), RenderError> {
        self.pass(scene, camera, Only::All, Reads { color: rgb, depth: false, id: true }, true)
    }

    /// [`Renderer::render_with_alone`] with RGB and depth read back too (for recordings).
    pub fn render_all_with_alone(&mut self, scene: &PreparedScene, camera: &Camera) -> Result<(Frame, Vec<u32>), RenderError> {
        self.pass(scene, camera, Only::All, Reads { color: true, depth: true, id: true }, true)
    }

    /// Pixels object `i` covers when it stands alone on the table.
    pub fn alone_pixels(&mut self, scene: &PreparedScene, camera: &Camera, i: usize) -> Result<u32, RenderError> {
        if i >= scene.n_objects {
            return Err(RenderError::BadScene(format!("object {i} asked for in a scene of {}", scene.n_objects)));
        }
        let f = self.pass(scene, camera, Only::One(i), Reads { color: false, depth: false, id: true }, false)?;
        Ok(count_ids(&f.0.mask, scene.n_objects)[i])
    }

    /// A frame of the room alone, without objects: the benchmark's baseline.
    pub fn render_room(&mut self, scene: &PreparedScene, camera: &Camera) -> Result<Frame, RenderError> {
        Ok(self.pass(scene, camera, Only::Room, Reads { color: true, depth: true, id: true }, false)?.0)
    }

    fn ensure_atlas(&mut self, width: u32, height: u32, n: u32) -> Result<(), RenderError> {
        if self.atlas.as_ref().is_some_and(|a| a.tile_w == width && a.tile_h == height && a.tiles >= n) {
            return Ok(());
        }
        let max = self.device.limits().max_texture_dimension_2d;
        let tiles = n.next_power_of_two().max(2);
        let cols = (max / width).clamp(1, tiles);
        let rows = tiles.div_ceil(cols);
        if rows * height > max {
            // The image size is fine; the scene has more objects than one atlas holds.
            return Err(RenderError::TooManyObjects { objects: n as usize, max: ((max / height) * cols) as usize, width, height });
        }
        let size = wgpu::Extent3d { width: cols * width, height: rows * height, depth_or_array_layers: 1 };
        let tex = |label: &str, format: wgpu::TextureFormat, usage: wgpu::TextureUsages| {
            self.device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let id = tex("atlas id", wgpu::TextureFormat::R32Uint, wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC);
        let zbuf =
            tex("atlas zbuf", wgpu::TextureFormat::Depth32Float, wgpu::TextureUsages::RENDER_ATTACHMENT).create_view(&Default::default());
        let padded_row = (4 * size.width).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let read = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("atlas read"),
            size: padded_row as u64 * size.height as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        self.atlas = Some(Atlas {
            tile_w: width,
            tile_h: height,
            cols,
            tiles,
            id_view: id.create_view(&Default::default()),
            id,
            zbuf,
            read,
            padded_row,
            height: size.height,
        });
        Ok(())
    }

    fn ensure_targets(&mut self, width: u32, height: u32) -> Result<(), RenderError> {
        let max = self.device.limits().max_texture_dimension_2d;
        if width == 0 || height == 0 || width > max || height > max {
            return Err(RenderError::BadSize { width, height, max });
        }
        if self.targets.as_ref().is_some_and(|t| t.width == width && t.height == height) {
            return Ok(());
        }
        let size = wgpu::Extent3d { width, height, depth_or_array_layers: 1 };
        let tex = |label: &str, format: wgpu::TextureFormat, copy: bool| {
            self.device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage: wgpu::TextureUsages::RENDER_ATTACHMENT
                    | if copy { wgpu::TextureUsages::COPY_SRC } else { wgpu::TextureUsages::empty() },
                view_formats: &[],
            })
        };
        let color = tex("color", wgpu::TextureFormat::Rgba8Unorm, true);
        let depth_m = tex("depth_m", wgpu::TextureFormat::R32Uint, true);
        let id = tex("id", wgpu::TextureFormat::R32Uint, true);
        let zbuf = tex("zbuf", wgpu::TextureFormat::Depth32Float, false).create_view(&Default::default());
        let padded_row = (4 * width).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let buf = |label: &str| {
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: padded_row as u64 * height as u64,
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            })
        };
        let read = [buf("read color"), buf("read depth"), buf("read id")];
        self.targets = Some(Targets {
            width,
            height,
            color_view: color.create_view(&Default::default()),
            depth_m_view: depth_m.create_view(&Default::default()),
            id_view: id.create_view(&Default::default()),
            color,
            depth_m,
            id,
            zbuf,
            read,
            padded_row,
        });
        Ok(())
    }

    /// Renders `scene` from `camera` into the targets (and, when `alone`, every object by itself
    /// into the atlas), then reads back what `reads` asks for and each object's alone pixels.
    fn pass(
        &mut self,
        scene: &PreparedScene,
        camera: &Camera,
        only: Only,
        reads: Reads,
        alone: bool,
    ) -> Result<(Frame, Vec<u32>), RenderError> {
        let (width, height) = (camera.model.width, camera.model.height);
        self.ensure_targets(width, height)?;
        let alone = alone && scene.n_objects > 0;
        if alone {
            self.ensure_atlas(width, height, scene.n_objects as u32)?;
        }
        let g = globals(camera, &scene.look)?;
        // Pixel rectangles [x0, y0, x1, y1) that hold each object, for its alone tile.
        let rects: Vec<[u32; 4]> =
            if alone { scene.bounds.iter().map(|b| screen_rect(&g.view_proj, b, width, height)).collect() } else { Vec::new() };
        self.queue.write_buffer(&self.globals, 0, bytemuck::bytes_of(&g));
        let t = self.targets.as_ref().ok_or_else(|| RenderError::Readback("render targets missing".into()))?;
        let atlas = match alone {
            true => Some(self.atlas.as_ref().ok_or_else(|| RenderError::Readback("alone atlas missing".into()))?),
            false => None,
        };
        let mut enc = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("frame") });
        self.encode_scene(&mut enc, t, scene, only);
        if let Some(a) = atlas {
            self.encode_alone(&mut enc, a, scene, &rects, width, height);
            copy_to_buffer(&mut enc, &a.id, &a.read, a.padded_row, a.cols * width, a.height);
        }
        let sources = [(&t.color, reads.color), (&t.depth_m, reads.depth), (&t.id, reads.id)];
        let wanted: Vec<usize> = (0..3).filter(|&k| sources[k].1).collect();
        for &k in &wanted {
            copy_to_buffer(&mut enc, sources[k].0, &t.read[k], t.padded_row, width, height);
        }
        self.queue.submit([enc.finish()]);
        let mut buffers: Vec<&wgpu::Buffer> = wanted.iter().map(|&k| &t.read[k]).collect();
        buffers.extend(atlas.map(|a| &a.read));
        self.map_all(&buffers)?;
        let frame = read_targets(t, &wanted, width, height)?;
        let alone_px = match atlas {
            Some(a) => read_alone(a, &rects, width, height)?,
            None => Vec::new(),
        };
        Ok((frame, alone_px))
    }

    /// The scene pass: colour, depth in metres and instance ids, drawing what `only` keeps.
    fn encode_scene(&self, enc: &mut wgpu::CommandEncoder, t: &Targets, scene: &PreparedScene, only: Only) {
        let bg = scene.look.background;
        let attach = |view, clear: wgpu::Color| {
            Some(wgpu::RenderPassColorAttachment {
                view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations { load: wgpu::LoadOp::Clear(clear), store: wgpu::StoreOp::Store },
            })
        };
        let mut rp = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("scene"),
            color_attachments: &[
                attach(&t.color_view, wgpu::Color { r: bg[0] as f64, g: bg[1] as f64, b: bg[2] as f64, a: 1.0 }),
                attach(&t.depth_m_view, wgpu::Color::TRANSPARENT),
                attach(&t.id_view, wgpu::Color::TRANSPARENT),
            ],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &t.zbuf,
                depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Discard }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        rp.set_pipeline(&self.pipeline);
        rp.set_bind_group(0, &self.bind_group, &[]);
        rp.set_vertex_buffer(0, self.vertices.slice(..));
        rp.set_index_buffer(self.indices.slice(..), wgpu::IndexFormat::Uint32);
        for &(range, slot, obj) in &scene.draws {
            let keep = match only {
                Only::All => true,
                Only::Room => obj.is_none(),
                Only::One(i) => obj.is_none() || obj == Some(i),
            };
            if !keep || range.count == 0 {
                continue;
            }
            rp.set_vertex_buffer(1, scene.instances.slice(slot * INSTANCE_SIZE..(slot + 1) * INSTANCE_SIZE));
            rp.draw_indexed(range.first..range.first + range.count, 0, 0..1);
        }
    }

    /// The alone pass: each object with the table only, in its own atlas tile, ids only.
    fn encode_alone(&self, enc: &mut wgpu::CommandEncoder, a: &Atlas, scene: &PreparedScene, rects: &[[u32; 4]], width: u32, height: u32) {
        let mut rp = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("alone atlas"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &a.id_view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations { load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT), store: wgpu::StoreOp::Store },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &a.zbuf,
                depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Discard }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        rp.set_pipeline(&self.mask_pipeline);
        rp.set_bind_group(0, &self.bind_group, &[]);
        rp.set_vertex_buffer(0, self.vertices.slice(..));
        rp.set_index_buffer(self.indices.slice(..), wgpu::IndexFormat::Uint32);
        for (i, &[x0, y0, x1, y1]) in rects.iter().enumerate() {
            if x1 <= x0 || y1 <= y0 {
                continue;
            }
            let (tx, ty) = ((i as u32 % a.cols) * width, (i as u32 / a.cols) * height);
            rp.set_viewport(tx as f32, ty as f32, width as f32, height as f32, 0.0, 1.0);
            // Only the object's pixels can count, so the table is drawn only around it:
            // most of the atlas's cost was the table, drawn once per object.
            rp.set_scissor_rect(tx + x0, ty + y0, x1 - x0, y1 - y0);
            // The table (the only room part that could hide an object) and the object.
            for (k, &(range, slot, obj)) in scene.draws.iter().enumerate() {
                // Its contact shadow too: in the scene it hides the object's lowest
                // fraction of a millimetre, and must do so alone as well.
                let is_table = k == 0;
                if (is_table || obj == Some(i)) && range.count > 0 {
                    rp.set_vertex_buffer(1, scene.instances.slice(slot * INSTANCE_SIZE..(slot + 1) * INSTANCE_SIZE));
                    rp.draw_indexed(range.first..range.first + range.count, 0, 0..1);
                }
            }
        }
    }

    /// Maps every readback buffer, waiting for the device at most [`READBACK_TIMEOUT`].
    fn map_all(&self, buffers: &[&wgpu::Buffer]) -> Result<(), RenderError> {
        let (tx, rx) = mpsc::channel();
        for (k, b) in buffers.iter().enumerate() {
            let tx = tx.clone();
            b.slice(..).map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send((k, r.is_ok()));
            });
        }
        drop(tx);
        self.device
            .poll(wgpu::PollType::Wait { submission_index: None, timeout: Some(READBACK_TIMEOUT) })
            .map_err(|e| RenderError::Readback(format!("waiting for the device: {e}")))?;
        for _ in 0..buffers.len() {
            match rx.recv_timeout(READBACK_TIMEOUT) {
                Ok((_, true)) => {}
                Ok((k, false)) => return Err(RenderError::Readback(format!("mapping readback buffer {k} failed"))),
                Err(_) => return Err(RenderError::Readback("the device never finished the frame".into())),
            }
        }
        Ok(())
    }
}

/// Copies a `width` x `height` texture into a readback buffer whose rows are `padded_row` bytes.
fn copy_to_buffer(enc: &mut wgpu::CommandEncoder, tex: &wgpu::Texture, buffer: &wgpu::Buffer, padded_row: u32, width: u32, height: u32) {
    enc.copy_texture_to_buffer(
        wgpu::TexelCopyTextureInfo { texture: tex, mip_level: 0, origin: wgpu::Origin3d::ZERO, aspect: wgpu::TextureAspect::All },
        wgpu::TexelCopyBufferInfo {
            buffer,
            layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(padded_row), rows_per_image: Some(height) },
        },
        wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
    );
}

/// RGB, depth in metres and the instance mask from the mapped targets `wanted` names
/// (0 colour, 1 depth, 2 ids); the others stay empty. Unmaps what it read.
fn read_targets(t: &Targets, wanted: &[usize], width: u32, height: u32) -> Result<Frame, RenderError> {
    let n = (width * height) as usize;
    let row = t.padded_row as usize;
    let (mut rgb, mut depth, mut mask) = (Vec::new(), Vec::new(), Vec::new());
    for &k in wanted {
        {
            let view =
                t.read[k].slice(..).get_mapped_range().map_err(|e| RenderError::Readback(format!("reading mapped buffer {k}: {e}")))?;
            let bytes: &[u8] = &view;
            let w = width as usize;
            // Rows start at multiples of 256 bytes in a mapped buffer, so they cast to
            // 4-byte texels directly (the slow path only if a driver maps unaligned).
            let texels = |y: usize| -> std::borrow::Cow<'_, [u32]> {
                let r = &bytes[y * row..y * row + 4 * w];
                match bytemuck::try_cast_slice::<u8, u32>(r) {
                    Ok(t) => std::borrow::Cow::Borrowed(t),
                    Err(_) => std::borrow::Cow::Owned(r.chunks_exact(4).map(|c| u32::from_ne_bytes([c[0], c[1], c[2], c[3]])).collect()),
                }
            };
            match k {
                0 => {
                    rgb.resize(3 * n, 0);
                    for (y, out) in rgb.chunks_exact_mut(3 * w).enumerate() {
                        // Byte by byte, not `copy_from_slice`: a 3-byte copy is a call per
                        // pixel at the test profile's opt-level 1.
                        for (d, s) in out.chunks_exact_mut(3).zip(bytes[y * row..y * row + 4 * w].chunks_exact(4)) {
                            d[0] = s[0];
                            d[1] = s[1];
                            d[2] = s[2];
                        }
                    }
                }
                1 => {
                    depth.reserve(n);
                    for y in 0..height as usize {
                        depth.extend(texels(y).iter().map(|&t| f32::from_bits(u32::from_le(t))));
                    }
                }
                _ => {
                    mask.reserve(n);
                    for y in 0..height as usize {
                        mask.extend(texels(y).iter().map(|&t| u32::from_le(t).min(u16::MAX as u32) as u16));
                    }
                }
            }
        }
        t.read[k].unmap();
    }
    Ok(Frame { width, height, rgb, depth, mask })
}

/// Each object's pixel count in its own tile of the mapped atlas (its id is its index + 1).
fn read_alone(a: &Atlas, rects: &[[u32; 4]], width: u32, height: u32) -> Result<Vec<u32>, RenderError> {
    let mut alone_px = Vec::with_capacity(rects.len());
    {
        let view = a.read.slice(..).get_mapped_range().map_err(|e| RenderError::Readback(format!("reading the alone atlas: {e}")))?;
        let bytes: &[u8] = &view;
        for (i, &[x0, y0, x1, y1]) in rects.iter().enumerate() {
            let (tx, ty) = ((i as u32 % a.cols) * width, (i as u32 / a.cols) * height);
            let want = (i as u32 + 1).to_le_bytes();
            let mut c = 0u32;
            for y in ty + y0..ty + y1.max(y0) {
                let r = &bytes[y as usize * a.padded_row as usize + 4 * (tx + x0) as usize..][..4 * x1.saturating_sub(x0) as usize];
                c += r.chunks_exact(4).filter(|p| **p == want).count() as u32;
            }
            alone_px.push(c);
        }
    }
    a.read.unmap();
    Ok(alone_px)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Only {
    All,
    Room,
    One(usize),
}

fn instance(x: f32, y: f32, z: f32, yaw: f32, tint: [f32; 3], id: u32) -> Instance {
    let (s, c) = yaw.sin_cos();
    // Columns of rot_z(yaw): (c, s, 0), (-s, c, 0), (0, 0, 1); translation in .w.
    Instance { c: [[c, s, 0.0, x], [-s, c, 0.0, y], [0.0, 0.0, 1.0, z]], tint: [tint[0], tint[1], tint[2], 1.0], id, _pad: [0; 3] }
}

/// Tries the backends `options` (or `ROEP_RENDER_BACKEND` under `auto`) allow, in order, and
/// names each one that offered no adapter.
fn find_adapter(options: &RenderOptions) -> Result<wgpu::Adapter, RenderError> {
    let backend = match std::env::var("ROEP_RENDER_BACKEND") {
        Ok(v) if options.backend == Backend::Auto => {
            v.parse::<Backend>().map_err(|e| RenderError::BadOption(format!("ROEP_RENDER_BACKEND: {e}")))?
        }
        _ => options.backend,
    };
    let order: &[wgpu::Backends] = match backend {
        Backend::Auto => &[wgpu::Backends::VULKAN, wgpu::Backends::GL],
        Backend::Vulkan => &[wgpu::Backends::VULKAN],
        Backend::Gl => &[wgpu::Backends::GL],
    };
    let mut tried = Vec::new();
    let mut found = None;
    for &b in order {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = b;
        desc.flags = wgpu::InstanceFlags::empty().with_env();
        let instance = wgpu::Instance::new(desc);
        let opts = wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            ..Default::default()
        };
        match pollster::block_on(instance.request_adapter(&opts)) {
            Ok(a) => {
                found = Some(a);
                break;
            }
            Err(e) => tried.push(format!("{b:?}: {e}")),
        }
    }
    found.ok_or_else(|| RenderError::NoAdapter { tried: tried.join("; ") })
}

/// The first adapter of the backends `options` allow (Vulkan, then GL), its device and queue,
/// and the adapter in words.
fn open_device(options: &RenderOptions) -> Result<(wgpu::Device, wgpu::Queue, String), RenderError> {
    let adapter = find_adapter(options)?;
    let info = adapter.get_info();
    let adapter_name = format!("{} ({:?}, {})", info.name, info.backend, info.driver);
    tracing::info!(adapter = %adapter_name, "render adapter");
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("roep-render"),
        required_features: wgpu::Features::empty(),
        required_limits: wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits()),
        experimental_features: wgpu::ExperimentalFeatures::disabled(),
        memory_hints: wgpu::MemoryHints::Performance,
        trace: wgpu::Trace::Off,
    }))
    .map_err(|e| RenderError::Device { adapter: adapter_name.clone(), reason: e.to_string() })?;

    Ok((device, queue, adapter_name))
}

/// The catalog's objects, their contact shadows and the room, in one vertex and one index buffer.
struct Meshes {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    objects: Vec<MeshRange>,
    extents: Vec<[f32; 3]>,
    shadows: Vec<MeshRange>,
    room: [MeshRange; 3],
}

fn upload_meshes(device: &wgpu::Device, catalog: &Catalog) -> Result<Meshes, RenderError> {
    let mut all = Mesh::new();
    let push = |m: Mesh, all: &mut Mesh| {
        let first = all.indices.len() as u32;
        let count = m.indices.len() as u32;
        all.add(m, crate::mesh::Xf::IDENTITY);
        MeshRange { first, count }
    };
    let mut object_meshes = Vec::with_capacity(catalog.len());
    let mut object_extents = Vec::with_capacity(catalog.len());
    for spec in catalog.objects() {
        let m = models::object_mesh(spec).ok_or_else(|| RenderError::UnknownModel {
            object: spec.name.clone(),
            model: spec.model.clone(),
            known: models::MODELS.join(", "),
        })?;
        object_extents.push(extent(&m));
        object_meshes.push(push(m, &mut all));
    }
    let shadow_meshes: Vec<MeshRange> = catalog.objects().iter().map(|spec| push(models::shadow_mesh(spec), &mut all)).collect();
    let room = models::room();
    let room = [push(room.table, &mut all), push(room.floor, &mut all), push(room.walls, &mut all)];
    use wgpu::util::DeviceExt;
    let vertices = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("vertices"),
        contents: bytemuck::cast_slice(&all.vertices),
        usage: wgpu::BufferUsages::VERTEX,
    });
    let indices = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("indices"),
        contents: bytemuck::cast_slice(&all.indices),
        usage: wgpu::BufferUsages::INDEX,
    });
    Ok(Meshes { vertices, indices, objects: object_meshes, extents: object_extents, shadows: shadow_meshes, room })
}

/// The uniform buffer with its bind group, the scene pipeline (colour, depth, id) and the mask
/// pipeline (id only, for the alone atlas).
struct Pipelines {
    globals: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    scene: wgpu::RenderPipeline,
    mask: wgpu::RenderPipeline,
}

fn create_pipelines(device: &wgpu::Device, adapter: &str) -> Result<Pipelines, RenderError> {
    let globals = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("globals"),
        size: std::mem::size_of::<Globals>() as u64,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("globals"),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer { ty: wgpu::BufferBindingType::Uniform, has_dynamic_offset: false, min_binding_size: None },
            count: None,
        }],
    });
    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("globals"),
        layout: &bgl,
        entries: &[wgpu::BindGroupEntry { binding: 0, resource: globals.as_entire_binding() }],
    });
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("roep"),
        bind_group_layouts: &[Some(&bgl)],
        immediate_size: 0,
    });
    let module = device
        .create_shader_module(wgpu::ShaderModuleDescriptor { label: Some("roep shader"), source: wgpu::ShaderSource::Wgsl(SHADER.into()) });
    let color_targets = [
        Some(wgpu::ColorTargetState {
            format: wgpu::TextureFormat::Rgba8Unorm,
            blend: Some(wgpu::BlendState::ALPHA_BLENDING),
            write_mask: wgpu::ColorWrites::ALL,
        }),
        // Depth in metres as the bits of an f32: R32Float is not renderable on GL ES.
        Some(wgpu::TextureFormat::R32Uint.into()),
        Some(wgpu::TextureFormat::R32Uint.into()),
    ];
    let mask_targets = [Some(wgpu::TextureFormat::R32Uint.into())];
    let make = |label, fs, targets: &[_]| render_pipeline(device, &layout, &module, label, fs, targets);
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let pipeline = make("roep", "fs", &color_targets);
    let mask_pipeline = make("roep mask", "fs_mask", &mask_targets);
    if let Some(e) = pollster::block_on(scope.pop()) {
        use std::error::Error as _;
        let mut reason = e.to_string();
        let mut src = e.source();
        while let Some(s) = src {
            reason.push_str(&format!(": {s}"));
            src = s.source();
        }
        return Err(RenderError::Device {
            adapter: adapter.to_string(),
            reason: format!("the render pipeline is not supported: {reason}"),
        });
    }
    Ok(Pipelines { globals, bind_group, scene: pipeline, mask: mask_pipeline })
}

/// A triangle-list pipeline with a depth test over roep's vertex and instance layouts.
fn render_pipeline(
    device: &wgpu::Device,
    layout: &wgpu::PipelineLayout,
    module: &wgpu::ShaderModule,
    label: &str,
    fs: &str,
    targets: &[Option<wgpu::ColorTargetState>],
) -> wgpu::RenderPipeline {
    let vertex_attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Unorm8x4];
    let instance_attrs = wgpu::vertex_attr_array![3 => Float32x4, 4 => Float32x4, 5 => Float32x4, 6 => Float32x4, 7 => Uint32];
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(label),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module,
            entry_point: Some("vs"),
            compilation_options: Default::default(),
            buffers: &[
                Some(wgpu::VertexBufferLayout {
                    array_stride: std::mem::size_of::<Vertex>() as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &vertex_attrs,
                }),
                Some(wgpu::VertexBufferLayout {
                    array_stride: INSTANCE_SIZE,
                    step_mode: wgpu::VertexStepMode::Instance,
                    attributes: &instance_attrs,
                }),
            ],
        },
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            // Open rims, decals and thin lids are seen from both sides.
            cull_mode: None,
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: wgpu::TextureFormat::Depth32Float,
            depth_write_enabled: Some(true),
            depth_compare: Some(wgpu::CompareFunction::Less),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState { module, entry_point: Some(fs), compilation_options: Default::default(), targets }),
        multiview_mask: None,
        cache: None,
    })
}

/// (radius around the vertical axis, lowest z, highest z) of a model's vertices: a cylinder
/// that holds it at any yaw.
fn extent(m: &Mesh) -> [f32; 3] {
    let mut e = [0.0f32, f32::INFINITY, f32::NEG_INFINITY];
    for v in &m.vertices {
        e[0] = e[0].max(v.pos[0].hypot(v.pos[1]));
        e[1] = e[1].min(v.pos[2]);
        e[2] = e[2].max(v.pos[2]);
    }
    if m.vertices.is_empty() {
        e[1] = 0.0;
        e[2] = 0.0;
    }
    e
}

/// The pixel rectangle [x0, y0, x1, y1) that holds the projection of the box `b`, with a
/// pixel's margin for rasterisation; the whole image when a corner lies behind the camera.
fn screen_rect(view_proj: &[[f32; 4]; 4], b: &[V3; 2], width: u32, height: u32) -> [u32; 4] {
    let (mut u0, mut v0, mut u1, mut v1) = (f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY);
    for k in 0..8 {
        let p = [b[k & 1][0], b[(k >> 1) & 1][1], b[(k >> 2) & 1][2], 1.0];
        let clip: [f32; 4] = std::array::from_fn(|i| (0..4).map(|j| view_proj[j][i] * p[j]).sum());
        // NaN (a degenerate matrix) falls back to the whole frame as well.
        if clip[3].partial_cmp(&NEAR) != Some(std::cmp::Ordering::Greater) {
            return [0, 0, width, height];
        }
        let (u, v) = ((clip[0] / clip[3] + 1.0) * 0.5 * width as f32, (1.0 - clip[1] / clip[3]) * 0.5 * height as f32);
        (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
    }
    let clamp = |x: f32, hi: u32| x.clamp(0.0, hi as f32) as u32;
    [clamp(u0.floor() - 1.0, width), clamp(v0.floor() - 1.0, height), clamp(u1.ceil() + 1.0, width), clamp(v1.ceil() + 1.0, height)]
}

/// The projection that puts a world point where `Camera::project` does: pixel `u` maps to
/// NDC `2u/W - 1`, `v` (down) to `1 - 2v/H`, and depth to `[0, 1]` between NEAR and FAR.
fn globals(camera: &Camera, look: &Look) -> Result<Globals, RenderError> {
    let m = camera.model;
    let f = m.focal_px();
    if !(f.is_finite() && f > 0.0) {
        return Err(RenderError::BadOption(format!("camera field of view {} degrees gives no valid focal length", m.hfov_deg)));
    }
    let (sx, sy) = (2.0 * f / m.width as f32, 2.0 * f / m.height as f32);
    let a = FAR / (FAR - NEAR);
    let b = -FAR * NEAR / (FAR - NEAR);
    let dot = |u: [f32; 3], v: [f32; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    let (r, u, fw, e) = (camera.right, camera.up, camera.forward, camera.eye);
    let rows = [
        [sx * r[0], sx * r[1], sx * r[2], -sx * dot(r, e)],
        [sy * u[0], sy * u[1], sy * u[2], -sy * dot(u, e)],
        [a * fw[0], a * fw[1], a * fw[2], -a * dot(fw, e) + b],
        [fw[0], fw[1], fw[2], -dot(fw, e)],
    ];
    let mut cols = [[0.0f32; 4]; 4];
    for (j, col) in cols.iter_mut().enumerate() {
        for (i, v) in col.iter_mut().enumerate() {
            *v = rows[i][j];
        }
    }
    let l = crate::mesh::v_norm(look.light_dir);
    Ok(Globals {
        view_proj: cols,
        eye: [e[0], e[1], e[2], 1.0],
        forward: [fw[0], fw[1], fw[2], 0.0],
        light: [l[0], l[1], l[2], look.light_intensity],
        ambient: [look.ambient[0], look.ambient[1], look.ambient[2], 0.0],
    })
}

/// Mesa complains on every device creation when `XDG_RUNTIME_DIR` is unset; point it at a
/// private temporary directory. Done once, before any thread of ours reads the environment.
fn ensure_runtime_dir() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
            let dir = std::env::temp_dir().join(format!("roep-xdg-{}", std::process::id()));
            if std::fs::create_dir_all(&dir).is_ok() {
                #[cfg(unix)]
                {
                    use std::os::unix::fs::PermissionsExt;
                    let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
                }
                std::env::set_var("XDG_RUNTIME_DIR", &dir);
            }
        }
    });
}

/// A camera at `eye` looking at `target`, level (no roll), with the sim's axis conventions.
pub fn look_at(eye: [f32; 3], target: [f32; 3], model: roep_sim::world::CameraModel) -> Camera {
    use roep_sim::world::{cross, norm, sub};
    let d = sub(target, eye);
    let l = norm(d).max(1e-9);
    let forward = [d[0] / l, d[1] / l, d[2] / l];
    let r = cross(forward, [0.0, 0.0, 1.0]);
    let rl = norm(r).max(1e-9);
    let right = [r[0] / rl, r[1] / rl, r[2] / rl];
    let up = cross(right, forward);
    Camera { model, eye, forward, right, up }
}
