//! The renderer: an object the caller owns, which keeps its thread pool, its binned records
//! and per-thread scratch, and its [`Film`] from call to call.
//!
//! A frame is built by [`Renderer::add`]ing members (all at once, or batch by batch while the
//! user watches: the level of detail of the paper's title) and read with
//! [`Renderer::image`]. A new camera, image size, colour map or shading drops the members
//! drawn so far (the sums depend on them) and nothing else; the background is applied when
//! the film is read, so changing it keeps the members.

use std::sync::Arc;

use super::film::{Film, SumsMut, ViewKey};
use super::projection::{near_plane, Projector};
use super::shading::Shader;
use super::stream::Group;
use super::surfaces::Layers;
use super::grid::Target;
use super::tiles::{self, Workspace};
use super::{ColourMap, Image, Raster, Shading, MAX_FOOTPRINT};
use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::particles::ParticleView;
use crate::surface::Surface;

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
    /// The open members of a streamed frame (stream.rs), between [`Renderer::begin_stream`]
    /// and [`Renderer::end_stream`].
    stream: Option<Group>,
    /// Surfaces drawn into every member (surfaces.rs), their digest, and their steps for the
    /// current view and particle size (built on first use, dropped with the members).
    surfaces: Arc<Vec<Surface>>,
    surfaces_digest: u64,
    layers: Option<(u64, Arc<Layers>)>,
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
            stream: None,
            surfaces: Arc::new(Vec::new()),
            surfaces_digest: 0,
            layers: None,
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
            self.new_view();
        }
        Ok(())
    }

    /// A new image size and sub-pixel level (a new film, if they differ).
    pub fn set_size(&mut self, width: u32, height: u32, subpixel: u32) -> Result<()> {
        if (width, height, subpixel) != (self.film.width(), self.film.height(), self.film.subpixel()) {
            self.stream = None;
            self.layers = None;
            self.film = Film::new(width, height, subpixel, self.film.tracks_noise())?;
        }
        Ok(())
    }

    /// Keep (or stop keeping) the squared sums of the noise estimate; drops the members drawn
    /// if it changes.
    pub fn set_noise_tracking(&mut self, on: bool) -> Result<()> {
        if on != self.film.tracks_noise() {
            self.stream = None;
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
            self.new_view();
        }
        Ok(())
    }

    /// New shading parameters (drops the members drawn, if they differ).
    pub fn set_shading(&mut self, shading: Shading) {
        if shading != self.shading {
            self.shading = shading;
            self.new_view();
        }
    }

    /// Surfaces to draw with the particles (drops the members drawn, if they differ). At any
    /// sub-pixel level: each sub-pixel's nearest particle is seen through its output pixel's
    /// steps.
    pub fn set_surfaces(&mut self, surfaces: Vec<Surface>) -> Result<()> {
        for s in &surfaces {
            s.check()?;
        }
        let digest = surfaces.iter().fold(surfaces.len() as u64, |h, s| h.rotate_left(17) ^ s.digest());
        if digest != self.surfaces_digest || surfaces.len() != self.surfaces.len() {
            self.surfaces = Arc::new(surfaces);
            self.surfaces_digest = digest;
            self.new_view();
        }
        Ok(())
    }

    /// The surfaces drawn with the particles.
    pub fn surfaces(&self) -> &[Surface] {
        &self.surfaces
    }

    /// The surfaces' steps for particles of size `sigma` (`None` without surfaces), built
    /// once per view.
    fn layers_for(&mut self, sigma: f64) -> Result<Option<Arc<Layers>>> {
        if self.surfaces.is_empty() {
            return Ok(None);
        }
        if let Some((s, l)) = &self.layers {
            if *s == sigma.to_bits() {
                return Ok(Some(l.clone()));
            }
        }
        let l = Arc::new(self.build_layers(sigma));
        self.layers = Some((sigma.to_bits(), l.clone()));
        Ok(Some(l))
    }

    fn build_layers(&self, sigma: f64) -> Layers {
        // The particles' near plane: their projection is at the sub-pixels' resolution.
        let near = near_plane(&self.camera, self.film.height() * self.film.subpixel(), sigma);
        let grid = self.film.grid;
        self.pool.install(|| Layers::build(&self.surfaces, &self.camera, &grid, &self.shading, &self.colours(), near))
    }

    /// The steps the film is read with: those of the members' particle size, or (an empty
    /// film) those of the view alone.
    fn read_layers(&self) -> Option<Arc<Layers>> {
        if self.surfaces.is_empty() {
            return None;
        }
        match (&self.layers, &self.film.view) {
            (Some((s, l)), Some(v)) if *s == v.sigma => Some(l.clone()),
            (_, Some(v)) => Some(Arc::new(self.build_layers(f64::from_bits(v.sigma)))),
            (_, None) => Some(Arc::new(self.build_layers(0.0))),
        }
    }

    /// The surfaces' steps of the current view, as [`Renderer::image`] reads them (for
    /// statistics: triangles and pixel steps).
    pub fn layers(&self) -> Option<Arc<Layers>> {
        self.read_layers()
    }

    /// A new view (camera, colours, shading or surfaces): the surfaces' steps and the members
    /// drawn go.
    fn new_view(&mut self) {
        self.layers = None;
        self.clear();
    }

    /// Forget the members drawn (buffers, pool and the surfaces' steps of the view stay).
    pub fn clear(&mut self) {
        self.stream = None;
        let film = &mut self.film;
        self.pool.install(|| film.clear());
    }

    fn view_key(&self, sigma: f64) -> ViewKey {
        let colours = self.colours().digest() ^ (self.shading.enabled as u64) << 1;
        let s = self.shading;
        let shading = [s.ambient, s.diffuse, s.specular, s.shininess].iter().fold(colours, |h, v| h.rotate_left(13) ^ v.to_bits() as u64);
        ViewKey::new(&self.camera, sigma, shading.rotate_left(29) ^ self.surfaces_digest)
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
        let layers = self.layers_for(particles.sigma)?;
        let first = particles.first_member as u64;
        self.film.hold(first + members.start as u64..first + members.end as u64)?;
        self.film.view = Some(key);
        let proj = Projector::new(&self.camera, (w * ls) as u32, (h * ls) as u32, particles.sigma);
        let colours = ColourMap { table: &self.table, smin: self.smin, smax: self.smax };
        let shader = Shader::new(&self.shading, proj.forward, &colours);
        let direct = self.raster == Raster::Direct && ls == 1;
        let Renderer { pool, film, workspace, .. } = self;
        let grid = film.grid;
        // The members are held already: the tiled rasteriser adds into a narrow film while
        // it stays narrow with them; the direct one into 64-bit sums.
        let (sums, squares, drawn) = film.targets(!direct);
        let layers = layers.as_deref();
        pool.install(|| match sums {
            SumsMut::Wide(sums) if direct => super::direct::draw(particles, members, &grid, &proj, &shader, Target { sums, squares, drawn, layers }),
            SumsMut::Wide(sums) => tiles::draw(particles, members, &grid, &proj, &shader, Target { sums, squares, drawn, layers }, workspace),
            SumsMut::Narrow(sums, stale) => tiles::draw_narrow(particles, members, &grid, &proj, &shader, (sums, stale, drawn, layers), workspace),
        });
        Ok(())
    }

    /// Open members `members` (global ids) for streaming: their particles then come in any
    /// number of parts ([`Renderer::stream_add`]) and [`Renderer::end_stream`] adds them to
    /// the film, with the bits [`Renderer::add`] gives with all their particles at once
    /// (stream.rs). Refuses members the film holds and sub-pixel levels above 1; a group
    /// already open is dropped. The camera, size, colours and shading must not change
    /// until the group ends (a change drops it).
    pub fn begin_stream(&mut self, members: std::ops::Range<u64>) -> Result<()> {
        self.stream = None;
        if self.film.subpixel() != 1 {
            return Err(Error::Invalid("streaming rendering draws at sub-pixel level 1".into()));
        }
        if members.is_empty() {
            return Err(Error::Invalid("a streamed group needs at least one member".into()));
        }
        if let Some(r) = self.film.member_ranges().iter().find(|r| members.start < r.end && r.start < members.end) {
            return Err(Error::Invalid(format!("members {}..{} overlap the members {}..{} the film already holds", members.start, members.end, r.start, r.end)));
        }
        let (w, h) = (self.film.width() as usize, self.film.height() as usize);
        self.stream = Some(Group::new(members, w, h));
        Ok(())
    }

    /// Bytes held by the open group's Z-buffers (0 when none is open).
    pub fn stream_bytes(&self) -> usize {
        self.stream.as_ref().map_or(0, |g| g.nbytes())
    }

    /// Draw a part of the open members' particles: `particles` holds members
    /// `first_member..first_member + repetitions`, all open.
    pub fn stream_add(&mut self, particles: &ParticleView) -> Result<()> {
        check_particles(particles)?;
        let Some(group) = self.stream.as_ref() else {
            return Err(Error::Invalid("no streamed group is open (begin_stream)".into()));
        };
        let ids = particles.first_member as u64..(particles.first_member + particles.repetitions()) as u64;
        if ids.start < group.members.start || ids.end > group.members.end {
            return Err(Error::Invalid(format!("members {}..{} are not all in the open group {}..{}", ids.start, ids.end, group.members.start, group.members.end)));
        }
        if !(particles.sigma > 0.0 && particles.sigma.is_finite()) {
            return Err(Error::Invalid(format!("particle size must be positive, got {}", particles.sigma)));
        }
        if group.sigma.is_some_and(|s| s != particles.sigma) {
            return Err(Error::Invalid("these particles have another size than the parts drawn so far".into()));
        }
        let (w, h) = (self.film.width() as usize, self.film.height() as usize);
        if self.camera.parallel_projection {
            let px = particles.sigma * self.camera.pixels_per_unit(0.0, h as u32);
            if px > MAX_FOOTPRINT as f64 {
                return Err(Error::Invalid(format!(
                    "particles would cover {px:.0} pixels each (at most {MAX_FOOTPRINT}); lower the zoom or the particle size"
                )));
            }
        }
        if let Some(held) = &self.film.view {
            if *held != self.view_key(particles.sigma) {
                return Err(Error::Invalid("these particles have another size than the members drawn so far".into()));
            }
        }
        let proj = Projector::new(&self.camera, w as u32, h as u32, particles.sigma);
        let colours = ColourMap { table: &self.table, smin: self.smin, smax: self.smax };
        let shader = Shader::new(&self.shading, proj.forward, &colours);
        let group = self.stream.as_mut().expect("checked above");
        group.sigma = Some(particles.sigma);
        self.pool.install(|| group.draw(particles, &proj, &shader));
        Ok(())
    }

    /// The open group's keys (stream.rs, `Group::keys`): `(depth bits, colour codes)`, one per
    /// open member and pixel.
    pub fn stream_keys(&self) -> Result<(&[u32], &[u64])> {
        self.stream.as_ref().map(|g| g.keys()).ok_or_else(|| Error::Invalid("no streamed group is open (begin_stream)".into()))
    }

    /// Replace the open group's keys with those of the same members over more parts (the
    /// nearest particles of every rank's cells, composited by the rule of `Group::draw`), drawn
    /// with particles of size `sigma` (the group takes it, if no part of its own gave one).
    pub fn set_stream_keys(&mut self, depth: &[u32], code: &[u64], sigma: f64) -> Result<()> {
        let Some(group) = self.stream.as_mut() else {
            return Err(Error::Invalid("no streamed group is open (begin_stream)".into()));
        };
        if !(sigma > 0.0 && sigma.is_finite()) {
            return Err(Error::Invalid(format!("particle size must be positive, got {sigma}")));
        }
        if group.sigma.is_some_and(|s| s != sigma) {
            return Err(Error::Invalid("these keys come from particles of another size than the parts drawn".into()));
        }
        group.set_keys(depth, code).map_err(Error::Invalid)?;
        group.sigma = Some(sigma);
        Ok(())
    }

    /// Close the open group: its members' winners go into the film, which then holds them.
    /// A group that got no part adds members with no particles (they show the background).
    pub fn end_stream(&mut self) -> Result<()> {
        let Some(group) = self.stream.take() else {
            return Err(Error::Invalid("no streamed group is open (begin_stream)".into()));
        };
        let layers = match group.sigma {
            Some(sigma) => self.layers_for(sigma)?,
            None => None,
        };
        self.film.hold(group.members.clone())?;
        if self.film.view.is_none() {
            if let Some(sigma) = group.sigma {
                self.film.view = Some(self.view_key(sigma));
            }
        }
        let Renderer { pool, film, .. } = self;
        let grid = film.grid;
        let (sums, squares, drawn) = film.wide_targets();
        pool.install(|| group.resolve(&grid, sums, squares, drawn, layers.as_deref()));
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
        let layers = self.read_layers();
        self.pool.install(|| self.film.resolve(background, layers.as_deref()))
    }

    /// [`Renderer::image`] as 8-bit values (`Film::resolve_u8`): `width x height x 3` bytes.
    pub fn image_u8(&self, background: [f32; 3]) -> Vec<u8> {
        let layers = self.read_layers();
        self.pool.install(|| self.film.resolve_u8(background, layers.as_deref()))
    }

    /// The film's estimated standard error (see [`Film::noise_estimate`]).
    pub fn noise_estimate(&self, background: [f32; 3]) -> Option<f64> {
        let layers = self.read_layers();
        self.pool.install(|| self.film.noise_estimate(background, layers.as_deref()))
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::Stream;
    use crate::render::film::Sums;
    use crate::render::grid::Grid;

    /// The film stays narrow (32-bit sums) while `members L_S^2 <= 4095`, widens once beyond,
    /// and gives the sums of the 64-bit path throughout: at L_S = 16 (15 members narrow), 10
    /// members then 30 more (the second call widens), against the tiled rasteriser drawing
    /// the 40 members into 64-bit sums at once; two narrow films merged within the bound
    /// stay narrow, beyond it widen, both with the same sums; a cleared film is narrow again.
    #[test]
    fn the_narrow_film_widens_with_the_same_sums() {
        let members = 40usize;
        let (positions, scalars, normals, offsets) = random_members(12, 8000, members);
        let table = [[0.1f32, 0.2, 0.9], [0.9, 0.5, 0.1], [0.3, 1.0, 0.2]];
        let colours = ColourMap { table: &table, smin: 0.0, smax: 1.0 };
        let camera = Camera::framing([0.0; 3], [1.0; 3], false);
        let (w, h, ls) = (40u32, 30u32, 16u32);
        // Footprints of several output pixels, so that sums pass 32 bits over 40 members.
        let sigma = 0.15;
        let view = ParticleView { positions: &positions, scalars: &scalars, normals: &normals, member_offsets: &offsets, sigma, first_member: 0 };
        let new = || Renderer::new(2, &camera, (w, h, ls), &colours, Shading::default(), false).unwrap();
        let narrow = |r: &Renderer| matches!(r.film.sums, Sums::Narrow(_));

        // The reference: the 40 members into 64-bit sums in one call of the tiled rasteriser.
        let grid = Grid::new(w as usize, h as usize, ls as usize);
        let proj = Projector::new(&camera, w * ls, h * ls, sigma);
        let shader = Shader::new(&Shading::default(), proj.forward, &colours);
        let mut want = vec![[0u64; 4]; grid.sum_len()];
        let mut drawn = vec![false; grid.tiles()];
        let mut ws = Workspace::new(2);
        let target = Target { sums: &mut want, squares: None, drawn: &mut drawn, layers: None };
        crate::render_pool(2).unwrap().install(|| tiles::draw(&view, 0..members, &grid, &proj, &shader, target, &mut ws));
        assert!(want.iter().any(|s| s[..3].iter().any(|&c| c > u32::MAX as u64)), "no sum beyond 32 bits");

        let mut r = new();
        assert!(narrow(&r));
        r.add(&view, 0..10).unwrap();
        assert!(narrow(&r), "10 members at L_S = 16 fit in 32 bits");
        let mut half = new();
        half.add(&view, 0..10).unwrap();
        r.add(&view, 10..members).unwrap();
        assert!(!narrow(&r), "40 members at L_S = 16 do not");
        assert_eq!(&r.film().raw().0[..], &want[..], "narrow then widened against 64-bit sums");

        // Merges: 5 + 5 members stay narrow (and equal the 10 drawn at once); 10 + 30 widen.
        let (mut a, mut b) = (new(), new());
        a.add(&view, 0..5).unwrap();
        b.add(&view, 5..10).unwrap();
        a.merge(b.film()).unwrap();
        assert!(narrow(&a), "5 + 5 members stay narrow");
        assert_eq!(a.film().raw().0, half.film().raw().0, "merged narrow films against one call");
        let mut c = new();
        c.add(&view, 10..members).unwrap();
        a.merge(c.film()).unwrap();
        assert!(!narrow(&a), "10 + 30 members widen");
        assert_eq!(&a.film().raw().0[..], &want[..], "merged beyond the bound against 64-bit sums");
        assert_eq!(image_bits(&a.image([0.1, 0.2, 0.3])), image_bits(&r.image([0.1, 0.2, 0.3])));

        r.clear();
        assert!(narrow(&r), "a cleared film is narrow again");
        r.add(&view, 0..10).unwrap();
        assert_eq!(r.film().raw().0, half.film().raw().0, "the narrow film after a clear");
    }

    /// A cleared narrow film leaves its tiles as they are (stale, undrawn); a frame of a new
    /// view that draws fewer tiles, a merge into it and its widening then give the sums and
    /// image of a fresh renderer of that view.
    #[test]
    fn stale_tiles_read_as_zeros() {
        let members = 40usize;
        let (positions, scalars, normals, offsets) = random_members(13, 8000, members);
        let table = [[0.1f32, 0.2, 0.9], [0.9, 0.5, 0.1]];
        let colours = ColourMap { table: &table, smin: 0.0, smax: 1.0 };
        let near = Camera::framing([0.0; 3], [1.0; 3], false);
        let mut far = near;
        far.zoom(0.4);
        let sigma = 0.05;
        let view = ParticleView { positions: &positions, scalars: &scalars, normals: &normals, member_offsets: &offsets, sigma, first_member: 0 };
        let new = |camera: &Camera| Renderer::new(2, camera, (96, 80, 16), &colours, Shading::default(), false).unwrap();
        let fresh = |range: std::ops::Range<usize>| {
            let mut r = new(&far);
            r.add(&view, range).unwrap();
            r
        };
        let mut r = new(&near);
        r.add(&view, 0..10).unwrap();
        r.set_camera(&far).unwrap();
        r.add(&view, 0..5).unwrap();
        let (stale, drawn) = (&r.film.stale, &r.film.drawn);
        assert!(stale.iter().any(|&s| s), "no tile left stale");
        assert!(stale.iter().zip(drawn).all(|(&s, &d)| !(s && d)), "a stale tile marked drawn");
        let bg = [0.1, 0.2, 0.3];
        let want = fresh(0..5);
        assert_eq!(r.film().raw().0, want.film().raw().0, "sums after a clear");
        assert_eq!(image_bits(&r.image(bg)), image_bits(&want.image(bg)), "image after a clear");
        let mut other = new(&far);
        other.add(&view, 5..8).unwrap();
        r.merge(other.film()).unwrap();
        assert_eq!(r.film().raw().0, fresh(0..8).film().raw().0, "a merge into a film with stale tiles");
        r.set_camera(&near).unwrap();
        r.add(&view, 0..10).unwrap();
        r.set_camera(&far).unwrap();
        r.add(&view, 0..3).unwrap();
        assert!(r.film.stale.iter().any(|&s| s));
        r.add(&view, 3..members).unwrap();
        assert!(!matches!(r.film.sums, Sums::Narrow(_)), "40 members at L_S = 16 widen");
        let want = fresh(0..members);
        assert_eq!(&r.film().raw().0[..], &want.film().raw().0[..], "widened with stale tiles");
        assert_eq!(image_bits(&r.image(bg)), image_bits(&want.image(bg)));
    }

    /// `n` particles uniform in the unit cube (random scalars and normal codes) in `members`
    /// equal members: positions, scalars, normals, member offsets.
    fn random_members(seed: u64, n: usize, members: usize) -> (Vec<[f32; 3]>, Vec<f32>, Vec<u32>, Vec<usize>) {
        let mut rng = Stream::new(seed, seed, seed as u32);
        let positions = (0..n).map(|_| [rng.uniform() as f32, rng.uniform() as f32, rng.uniform() as f32]).collect();
        let scalars = (0..n).map(|_| rng.uniform() as f32).collect();
        let normals = (0..n).map(|_| rng.next_u32() | 1).collect();
        (positions, scalars, normals, (0..=members).map(|m| m * n / members).collect())
    }

    fn image_bits(img: &Image) -> Vec<u32> {
        img.rgb.iter().map(|v| v.to_bits()).collect()
    }
}
