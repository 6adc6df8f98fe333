//! The simulated rig: a 6-DoF platform carrying an RGB-D camera at a hidden hand-eye transform.
//! Public to a controller: the commanded odometry, intrinsics and frames. Secret (only through the
//! sim's `sim/truth` key): the hand-eye transform X, the true platform pose and the camera pose.
//!
//! Frames: `world` (the scene), `home` (the platform's base pose), `hand` (the moving platform
//! flange), `camera` (OpenCV). `world_from_camera = world_from_home * home_from_hand * hand_from_camera`.

use acr_protocol::{DepthImage, Intrinsics, RgbImage};
use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::camera::{default_intrinsics, scaled_intrinsics};
use crate::noise::{self, NoiseConfig};
use crate::render::{Renderer, MAX_SUPERSAMPLING};
use crate::scene::edit::{self, SceneEdit};
use crate::scene::{Scene, SceneSpec};
use crate::truth::{self, Mask};
use crate::SimError;

/// Default hand-eye rotation: this angle about the unit axis along [`DEFAULT_HAND_EYE_AXIS`]
/// (well under the 60 degrees of ACR-D's convergence proof, and not aligned with any frame axis).
pub const DEFAULT_HAND_EYE_ANGLE_DEG: f64 = 15.0;
/// Direction of the default hand-eye rotation axis (normalised before use).
pub const DEFAULT_HAND_EYE_AXIS: [f64; 3] = [1.0, -2.0, 3.0];
/// Default hand-eye translation, metres: the camera's origin in the hand frame.
pub const DEFAULT_HAND_EYE_TRANSLATION: [f64; 3] = [0.05, 0.05, 0.05];
/// Default depth units per metre (TUM's 5000: 0.2 mm steps, 13.1 m range).
pub const DEFAULT_DEPTH_SCALE: f64 = 5000.0;
/// Default supersampling factor per axis.
pub const DEFAULT_SUPERSAMPLING: u32 = 2;

/// RNG stream kinds: each capture and each motion draws from its own stream of the seed, so a run
/// is reproducible whatever else happens between them. (Stream 0 makes the scene's textures.)
const STREAM_CAPTURE: u64 = 1 << 48;
const STREAM_MOTION: u64 = 2 << 48;

/// The default hidden hand-eye transform X (see the constants above).
pub fn default_hand_from_camera() -> Isometry3<f64> {
    let axis = Unit::new_normalize(Vector3::from(DEFAULT_HAND_EYE_AXIS));
    Isometry3::from_parts(
        Translation3::from(Vector3::from(DEFAULT_HAND_EYE_TRANSLATION)),
        UnitQuaternion::from_axis_angle(&axis, DEFAULT_HAND_EYE_ANGLE_DEG.to_radians()),
    )
}

/// Everything that defines a simulated rig.
#[derive(Clone, Debug, PartialEq)]
pub struct RigConfig {
    /// The scene, as a [`SceneSpec`] names it: `desk`, `rgbd:PATH`, `mesh:FILE`, ...
    pub scene: String,
    /// The camera's pose at home, world_from_camera; `None`: the scene's own default viewpoint.
    pub home_world_from_camera: Option<Isometry3<f64>>,
    /// Seeds the textures and every noise draw.
    pub seed: u64,
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Sub-samples per pixel and axis (1 to [`MAX_SUPERSAMPLING`]).
    pub supersampling: u32,
    /// The hidden hand-eye transform X: the camera's pose in the hand frame. Secret.
    pub hand_from_camera: Isometry3<f64>,
    /// Depth units per metre of the depth images.
    pub depth_scale: f64,
    /// The noise of images, depth and motion.
    pub noise: NoiseConfig,
    /// What changes in the scene after the first capture (the reference): every later frame
    /// shows the edited scene, as the illumination change relights every later frame.
    pub edits: Vec<SceneEdit>,
}

impl RigConfig {
    /// What the two halves of a split sim rig (`acr camera` and `acr platform --driver sim`) must
    /// be built from alike, as text: everything but the scene edits, the illumination change and
    /// the supersampling, which only the camera renders. Sent on `sim/hand`
    /// (`SimHand::rig_arguments`).
    pub fn shared_arguments(&self) -> String {
        let x = acr_protocol::Pose::from_isometry(&self.hand_from_camera);
        let home = match &self.home_world_from_camera {
            Some(h) => format!("{:?}", acr_protocol::Pose::from_isometry(h)),
            None => "the scene's".to_owned(),
        };
        let noise = NoiseConfig { illumination: None, ..self.noise };
        format!(
            "scene {}, home {home}, seed {}, hand-eye {x:?}, {}x{}, depth scale {}, noise {noise:?}",
            self.scene, self.seed, self.width, self.height, self.depth_scale
        )
    }
}

impl Default for RigConfig {
    fn default() -> Self {
        RigConfig {
            scene: "desk".to_owned(),
            home_world_from_camera: None,
            seed: 1,
            width: 640,
            height: 480,
            supersampling: DEFAULT_SUPERSAMPLING,
            hand_from_camera: default_hand_from_camera(),
            depth_scale: DEFAULT_DEPTH_SCALE,
            noise: NoiseConfig::default(),
            edits: Vec::new(),
        }
    }
}

/// A simulated platform and camera. At home (`home_from_hand` = identity) the camera sits at the
/// scene's default viewpoint.
pub struct Rig {
    config: RigConfig,
    scene: Scene,
    /// The scene with the configured edits, when there are any.
    edited: Option<Scene>,
    /// Where the first frame (the reference) was taken, world_from_camera.
    first_capture: Option<Isometry3<f64>>,
    renderer: Renderer,
    intrinsics: Intrinsics,
    world_from_home: Isometry3<f64>,
    home_from_hand: Isometry3<f64>,
    home_from_hand_commanded: Isometry3<f64>,
    captures: u64,
    motions: u64,
}

impl Rig {
    /// A rig at home in the scene `config` names. The camera is the scene's own where it has one
    /// (a capture's, scaled to the configured size), else [`default_intrinsics`].
    pub fn new(config: RigConfig) -> Result<Rig, SimError> {
        default_intrinsics(config.width, config.height).validate()?;
        if !(1..=MAX_SUPERSAMPLING).contains(&config.supersampling) {
            return Err(SimError::BadSupersampling { factor: config.supersampling, max: MAX_SUPERSAMPLING });
        }
        if !config.depth_scale.is_finite() || config.depth_scale <= 0.0 {
            return Err(SimError::BadDepthScale { scale: config.depth_scale });
        }
        let spec: SceneSpec = config.scene.parse()?;
        let scene = Scene::load(&spec, config.seed, config.home_world_from_camera)?;
        let intrinsics = match scene.camera() {
            Some(k) => scaled_intrinsics(k, config.width, config.height),
            None => default_intrinsics(config.width, config.height),
        };
        intrinsics.validate()?;
        let world_from_home = scene.default_world_from_camera() * config.hand_from_camera.inverse();
        let edited = if config.edits.is_empty() {
            None
        } else {
            let home = scene.default_world_from_camera();
            let view = edit::View { intrinsics: &intrinsics, world_from_camera: &home };
            Some(edit::apply(&scene, &config.edits, config.seed, &view)?)
        };
        Ok(Rig {
            config,
            scene,
            edited,
            first_capture: None,
            renderer: Renderer::new(),
            intrinsics,
            world_from_home,
            home_from_hand: Isometry3::identity(),
            home_from_hand_commanded: Isometry3::identity(),
            captures: 0,
            motions: 0,
        })
    }

    /// Moves the platform by `hand_motion` = `before_from_after` in the hand frame. The odometry
    /// follows the command exactly; the true pose also takes the execution error (if enabled).
    pub fn execute(&mut self, hand_motion: &Isometry3<f64>) {
        let error = match &self.config.noise.motion {
            Some(m) => noise::execution_error(hand_motion, m, &mut self.stream(STREAM_MOTION, self.motions)),
            None => Isometry3::identity(),
        };
        self.motions += 1;
        self.home_from_hand = self.home_from_hand * hand_motion * error;
        self.home_from_hand_commanded *= hand_motion;
    }

    /// A frame at the true camera pose with the configured image noise; depth (raw u16 at
    /// [`Rig::depth_scale`]) only when asked for.
    pub fn capture(&mut self, with_depth: bool) -> (RgbImage, Option<DepthImage>) {
        let world_from_camera = self.world_from_camera();
        let first = self.captures == 0;
        if first {
            self.first_capture = Some(world_from_camera);
        }
        let scene = match (&self.edited, first) {
            (Some(edited), false) => edited,
            _ => &self.scene,
        };
        let frame = self.renderer.draw(scene, &self.intrinsics, &world_from_camera, self.config.supersampling);
        let mut rng = self.stream(STREAM_CAPTURE, self.captures);
        self.captures += 1;
        let noise = self.config.noise;
        let mut rgb = frame.rgb;
        let width = rgb.width as usize;
        if let (Some(light), false) = (&noise.illumination, first) {
            noise::apply_illumination(&mut rgb.data, width, light);
        }
        let depth = with_depth.then(|| {
            let values = noise::sense_depth(&frame.depth, &rgb.data, width, self.config.depth_scale, &noise, &mut rng);
            DepthImage::from_values(rgb.width, rgb.height, self.config.depth_scale, &values)
        });
        if let Some(image_noise) = &noise.image {
            noise::apply_image_noise(&mut rgb.data, image_noise, &mut rng);
        }
        (rgb, depth)
    }

    fn stream(&self, kind: u64, counter: u64) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed);
        rng.set_stream(kind | counter);
        rng
    }

    /// Secret: the true camera pose in the world.
    pub fn world_from_camera(&self) -> Isometry3<f64> {
        self.world_from_camera_at(&self.home_from_hand)
    }

    /// Secret: where the camera is in the world when the hand is at `home_from_hand`.
    pub fn world_from_camera_at(&self, home_from_hand: &Isometry3<f64>) -> Isometry3<f64> {
        self.world_from_home * home_from_hand * self.config.hand_from_camera
    }

    /// Puts the hand at a true pose found elsewhere: the camera of a split sim rig renders where
    /// its platform (another process, which executes the motions and their errors) says the hand
    /// is. The odometry is left alone; no motion noise is drawn.
    pub fn place_hand(&mut self, home_from_hand: Isometry3<f64>) {
        self.home_from_hand = home_from_hand;
    }

    /// Secret: the hand-eye transform X.
    pub fn hand_from_camera(&self) -> Isometry3<f64> {
        self.config.hand_from_camera
    }

    /// Secret: the true platform pose, commanded motions with their execution errors.
    pub fn home_from_hand(&self) -> Isometry3<f64> {
        self.home_from_hand
    }

    /// Secret: where the platform's home is in the world.
    pub fn world_from_home(&self) -> Isometry3<f64> {
        self.world_from_home
    }

    /// Public: the platform's odometry, the product of the commanded motions.
    pub fn home_from_hand_commanded(&self) -> Isometry3<f64> {
        self.home_from_hand_commanded
    }

    /// The camera frames are rendered through (distortion-free).
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// Depth units per metre of captured depth images.
    pub fn depth_scale(&self) -> f64 {
        self.config.depth_scale
    }

    /// The noise the rig applies.
    pub fn noise(&self) -> &NoiseConfig {
        &self.config.noise
    }

    /// Replaces the noise the rig applies from the next capture or motion on.
    pub fn set_noise(&mut self, noise: NoiseConfig) {
        self.config.noise = noise;
    }

    /// The configuration the rig was built from (with any noise set since).
    pub fn config(&self) -> &RigConfig {
        &self.config
    }

    /// The scene as it was at the first capture.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The scene every capture after the first shows: edited, or as it was.
    pub fn scene_after(&self) -> &Scene {
        self.edited.as_ref().unwrap_or(&self.scene)
    }

    /// Secret: the truth mask of the configured edits at the reference view (the first capture's
    /// pose, or home before any capture): which pixels of the reference changed.
    pub fn truth_mask(&self) -> Result<Mask, SimError> {
        let at = self.first_capture.unwrap_or_else(|| self.world_from_camera_at(&Isometry3::identity()));
        let view = truth::View {
            intrinsics: &self.intrinsics,
            world_from_camera: &at,
            supersampling: self.config.supersampling,
        };
        truth::change_mask(&self.scene, self.scene_after(), &view)
    }

    /// Frames captured so far (the first one is never relit by the illumination change).
    pub fn captures(&self) -> u64 {
        self.captures
    }

    /// Motions executed so far.
    pub fn motions(&self) -> u64 {
        self.motions
    }
}
