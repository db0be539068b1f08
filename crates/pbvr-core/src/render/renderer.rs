//! The renderer: an object the caller owns, which keeps its thread pool, its binned records
//! and per-thread scratch, and its [`Film`] from call to call.
//!
//! A frame is built by [`Renderer::add`]ing members (all at once, or batch by batch while the
//! user watches: the level of detail of the paper's title) and read with
//! [`Renderer::image`]. A new camera, image size, colour map or shading drops the members
//! drawn so far (the sums depend on them) and nothing else; the background is applied when
//! the film is read, so changing it keeps the members.

use std::sync::Arc;

use super::film::{Film, ViewKey};
use super::projection::Projector;
use super::shading::Shader;
use super::tiles::{self, Target, Workspace};
use super::{ColourMap, Image, Raster, Shading, MAX_FOOTPRINT};
use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::particles::ParticleView;

pub struct Renderer {
    pool: Arc<rayon::ThreadPool>,
    camera: Camera,
    table: Vec<[f32; 3]>,
    smin: f64,
    smax: f64,
    shading: Shading,
    /// Which rasteriser draws (every choice gives the same bits).
    pub raster: Raster,
    film: Film,
    workspace: Workspace,
}

impl Renderer {
    /// A renderer on the render pool of `threads` threads (0 = all cores) for `size = (width, height,
    /// sub-pixel level)`; `track_noise` keeps the squared sums for
    /// [`Renderer::noise_estimate`] (sub-pixel level 1).
    pub fn new(threads: usize, camera: &Camera, size: (u32, u32, u32), colours: &ColourMap, shading: Shading, track_noise: bool) -> Result<Self> {
        camera.validate()?;
        colours.validate()?;
        let pool = crate::render_pool(threads)?;
        let workers = pool.current_num_threads();
        Ok(Renderer {
            pool,
            camera: *camera,
            table: colours.table.to_vec(),
            smin: colours.smin,
            smax: colours.smax,
            shading,
            raster: Raster::Auto,
            film: Film::new(size.0, size.1, size.2, track_noise)?,
            workspace: Workspace::new(workers),
        })
    }

    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    pub fn film(&self) -> &Film {
        &self.film
    }

    /// Members held by the film.
    pub fn members(&self) -> u64 {
        self.film.members()
    }

    fn colours(&self) -> ColourMap<'_> {
        ColourMap { table: &self.table, smin: self.smin, smax: self.smax }
    }

    /// A new camera (drops the members drawn, if it differs).
    pub fn set_camera(&mut self, camera: &Camera) -> Result<()> {
        camera.validate()?;
        if *camera != self.camera {
            self.camera = *camera;
            self.clear();
        }
        Ok(())
    }

    /// A new image size and sub-pixel level (a new film, if they differ).
    pub fn set_size(&mut self, width: u32, height: u32, subpixel: u32) -> Result<()> {
        if (width, height, subpixel) != (self.film.width(), self.film.height(), self.film.subpixel()) {
            self.film = Film::new(width, height, subpixel, self.film.tracks_noise())?;
        }
        Ok(())
    }

    /// Keep (or stop keeping) the squared sums of the noise estimate; drops the members drawn
    /// if it changes.
    pub fn set_noise_tracking(&mut self, on: bool) -> Result<()> {
        if on != self.film.tracks_noise() {
            self.film = Film::new(self.film.width(), self.film.height(), self.film.subpixel(), on)?;
        }
        Ok(())
    }

    /// A new colour map (drops the members drawn, if it differs).
    pub fn set_colours(&mut self, colours: &ColourMap) -> Result<()> {
        colours.validate()?;
        if colours.digest() != self.colours().digest() {
            self.table = colours.table.to_vec();
            (self.smin, self.smax) = (colours.smin, colours.smax);
            self.clear();
        }
        Ok(())
    }

    /// New shading parameters (drops the members drawn, if they differ).
    pub fn set_shading(&mut self, shading: Shading) {
        if shading != self.shading {
            self.shading = shading;
            self.clear();
        }
    }

    /// Forget the members drawn (buffers and pool stay).
    pub fn clear(&mut self) {
        let film = &mut self.film;
        self.pool.install(|| film.clear());
    }

    fn view_key(&self, sigma: f64) -> ViewKey {
        let colours = self.colours().digest() ^ (self.shading.enabled as u64) << 1;
        let s = self.shading;
        let shading = [s.ambient, s.diffuse, s.specular, s.shininess].iter().fold(colours, |h, v| h.rotate_left(13) ^ v.to_bits() as u64);
        ViewKey::new(&self.camera, sigma, shading)
    }

    /// Draw members `members` of `particles` (indices into its member offsets) into the film.
    /// Refuses members the film already holds (by global id: `particles.first_member` plus
    /// the index), and particles of another size than the ones drawn before.
    pub fn add(&mut self, particles: &ParticleView, members: std::ops::Range<usize>) -> Result<()> {
        check_particles(particles)?;
        let reps = particles.repetitions();
        if members.start > members.end || members.end > reps {
            return Err(Error::Invalid(format!("members {}..{} are outside the set's 0..{reps}", members.start, members.end)));
        }
        if members.is_empty() {
            return Ok(());
        }
        let (w, h, ls) = (self.film.width() as usize, self.film.height() as usize, self.film.subpixel() as usize);
        if !(particles.sigma > 0.0 && particles.sigma.is_finite()) {
            return Err(Error::Invalid(format!("particle size must be positive, got {}", particles.sigma)));
        }
        if self.camera.parallel_projection {
            let px = particles.sigma * self.camera.pixels_per_unit(0.0, (h * ls) as u32);
            if px > MAX_FOOTPRINT as f64 {
                return Err(Error::Invalid(format!(
                    "particles would cover {px:.0} pixels each (at most {MAX_FOOTPRINT}); lower the zoom or the particle size"
                )));
            }
        }
        let key = self.view_key(particles.sigma);
        if let Some(held) = &self.film.view {
            if *held != key {
                return Err(Error::Invalid("these particles have another size than the members drawn so far".into()));
            }
        }
        let first = particles.first_member as u64;
        self.film.hold(first + members.start as u64..first + members.end as u64)?;
        self.film.view = Some(key);
        let proj = Projector::new(&self.camera, (w * ls) as u32, (h * ls) as u32, particles.sigma);
        let colours = ColourMap { table: &self.table, smin: self.smin, smax: self.smax };
        let shader = Shader::new(&self.shading, proj.forward, &colours);
        let direct = self.raster == Raster::Direct && ls == 1;
        let Renderer { pool, film, workspace, .. } = self;
        let grid = film.grid;
        let target = Target { sums: &mut film.sums, squares: film.squares.as_deref_mut(), drawn: &mut film.drawn };
        pool.install(|| {
            if direct {
                super::direct::draw(particles, members, &grid, &proj, &shader, target);
            } else {
                tiles::draw(particles, members, &grid, &proj, &shader, target, workspace);
            }
        });
        Ok(())
    }

    /// Add another film of the same view and size holding other members (exact).
    pub fn merge(&mut self, other: &Film) -> Result<()> {
        let film = &mut self.film;
        self.pool.install(|| film.merge(other))
    }

    /// Replace the film's members and sums (see [`Film::set_raw`]); the view stays.
    pub fn set_film_raw(&mut self, sums: &[[u64; 4]], squares: Option<&[u64]>, held: &[(u64, u64)]) -> Result<()> {
        self.film.set_raw(sums, squares, held)
    }

    /// The image of the members held, uncovered pixels showing `background`.
    pub fn image(&self, background: [f32; 3]) -> Image {
        self.pool.install(|| self.film.resolve(background))
    }

    /// The film's estimated standard error (see [`Film::noise_estimate`]).
    pub fn noise_estimate(&self, background: [f32; 3]) -> Option<f64> {
        self.pool.install(|| self.film.noise_estimate(background))
    }
}

/// The particle arrays agree in length and their member offsets run from 0 to the count.
fn check_particles(particles: &ParticleView) -> Result<()> {
    let n = particles.positions.len();
    if particles.scalars.len() != n || particles.normals.len() != n {
        return Err(Error::Invalid("particle arrays differ in length".into()));
    }
    let reps = particles.repetitions();
    let offsets = particles.member_offsets;
    if reps == 0 || offsets[0] != 0 || offsets[reps] != n || offsets.windows(2).any(|w| w[0] > w[1]) {
        return Err(Error::Invalid("member offsets must run from 0 to the particle count".into()));
    }
    if offsets.windows(2).any(|w| w[1] - w[0] > u32::MAX as usize) {
        return Err(Error::Invalid(format!("a member holds more than {} particles; raise the repetition level", u32::MAX)));
    }
    Ok(())
}
