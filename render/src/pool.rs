//! A pool of renderers for worker threads: a renderer owns a device and its targets, so each
//! thread borrows one for a whole episode and gives it back when done.

use std::sync::Mutex;

use roep_sim::Catalog;

use crate::error::RenderError;
use crate::renderer::{RenderOptions, Renderer};

/// Renderers for one catalog and set of options, lent to threads and reused when given back.
pub struct RendererPool<'c> {
    catalog: &'c Catalog,
    options: RenderOptions,
    free: Mutex<Vec<Renderer>>,
    adapter: String,
}

impl<'c> RendererPool<'c> {
    /// Creates the first renderer at once, so that a missing graphics driver is reported here
    /// and not in the middle of an evaluation.
    pub fn new(catalog: &'c Catalog, options: RenderOptions) -> Result<Self, RenderError> {
        let first = Renderer::new(catalog, &options)?;
        let adapter = first.adapter().to_string();
        Ok(RendererPool { catalog, options, free: Mutex::new(vec![first]), adapter })
    }

    /// The first renderer's graphics adapter in words (see [`Renderer::adapter`]).
    pub fn adapter(&self) -> &str {
        &self.adapter
    }

    /// The catalog whose object meshes every renderer of the pool holds.
    pub fn catalog(&self) -> &'c Catalog {
        self.catalog
    }

    /// A free renderer, or a new one when all are in use.
    pub fn take(&self) -> Result<Lease<'_, 'c>, RenderError> {
        let free = self.free.lock().unwrap_or_else(|p| p.into_inner()).pop();
        let renderer = match free {
            Some(r) => r,
            None => Renderer::new(self.catalog, &self.options)?,
        };
        Ok(Lease { pool: self, renderer: Some(renderer) })
    }
}

/// A borrowed renderer; it goes back to its pool on drop.
pub struct Lease<'p, 'c> {
    pool: &'p RendererPool<'c>,
    renderer: Option<Renderer>,
}

impl std::ops::Deref for Lease<'_, '_> {
    type Target = Renderer;
    fn deref(&self) -> &Renderer {
        self.renderer.as_ref().expect("present until drop")
    }
}

impl std::ops::DerefMut for Lease<'_, '_> {
    fn deref_mut(&mut self) -> &mut Renderer {
        self.renderer.as_mut().expect("present until drop")
    }
}

impl Drop for Lease<'_, '_> {
    fn drop(&mut self) {
        if let Some(r) = self.renderer.take() {
            self.pool.free.lock().unwrap_or_else(|p| p.into_inner()).push(r);
        }
    }
}
