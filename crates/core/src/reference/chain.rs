//! Reference generation as composable layers, in the order of Section IV-B of Kumar &
//! Barth (Fig. 3's "reference generation" block):
//!
//! ```text
//! source (trajectory | recorded path | live marker) → p_ref
//!   → obstacle blending (eq. (20), crate::reference::obstacle)  → p_mod
//!   → projection onto the fitted half-ellipsoid      → p_proj → controller
//! ```
//!
//! The paper: "At each control update, the user marker is expressed in the actuator-fixed
//! frame and projected onto the fitted workspace ellipsoid … whenever it falls outside the
//! actuator's reachable workspace", and for obstacles "The modified reference is checked if
//! it is beyond the actuator's workspace (and if so, projected onto the reachable
//! ellipsoidal workspace) before being supplied to the controller". Projecting once, after
//! the blend, covers both: without an obstacle the blend is the identity.
//!
//! | symbol | meaning | unit |
//! |---|---|---|
//! | `t` | time since the start of the run | s |
//! | `p_ref` | nominal reference of the source | mm |
//! | `p_o` | obstacle position, if there is an obstacle | mm |
//! | `p` | the tip position used for `L`: the latest measured tip | mm |
//! | `p_mod` | the obstacle-modified reference | mm |
//! | `p_proj` | `p_mod` projected onto the half-ellipsoid ([`HalfEllipsoid::project`]) | mm |
//!
//! Nothing here reads a clock: `t` and the measured tip are passed in. The live sources
//! ([`SharedPoint`]) are shared cells that a server, a motion-capture client or a test
//! writes from outside while the loop reads them once per period.

use std::sync::{Arc, Mutex};

use nalgebra::Vector3;

use crate::reference::obstacle::{Blend, DistanceFrom, ObstacleConfig, ObstacleError, blend};
use crate::reference::trajectory::Trajectory;
use crate::reference::workspace::HalfEllipsoid;

/// A nominal reference: `p_ref(t)`, mm in the actuator frame.
pub trait ReferenceSource {
    /// The nominal reference at time `t` (s since the start of the run), mm.
    fn position(&mut self, t: f64) -> Vector3<f64>;
}

/// An obstacle position, when there is one: `p_o(t)`, mm in the actuator frame.
pub trait ObstacleSource {
    /// The obstacle at time `t` (s), mm; `None` when there is no obstacle now.
    fn position(&mut self, t: f64) -> Option<Vector3<f64>>;
}

/// A generated trajectory or a recorded path (`Trajectory::from_path_csv`) as a source.
impl ReferenceSource for Trajectory {
    fn position(&mut self, t: f64) -> Vector3<f64> {
        Trajectory::position(self, t)
    }
}

/// A recorded obstacle path (`t,x,y,z`, read with `Trajectory::from_path_csv`): present at
/// every t, holding its first point before its first sample and its last after the end.
impl ObstacleSource for Trajectory {
    fn position(&mut self, t: f64) -> Option<Vector3<f64>> {
        Some(Trajectory::position(self, t))
    }
}

/// A point shared between the control loop and the outside world (a live marker, a live
/// obstacle), mm. Clones share the cell. Only finite points are stored.
///
/// ```
/// use nalgebra::Vector3;
/// use softctl_core::reference::chain::{ReferenceSource, SharedPoint};
/// let marker = SharedPoint::new(Some(Vector3::new(0.0, 0.0, 215.0)));
/// let mut source = marker.clone();
/// marker.set(Some(Vector3::new(10.0, 0.0, 215.0))).unwrap();
/// assert_eq!(ReferenceSource::position(&mut source, 0.0).x, 10.0);
/// assert!(marker.set(Some(Vector3::new(f64::NAN, 0.0, 0.0))).is_err());
/// ```
#[derive(Debug, Clone, Default)]
pub struct SharedPoint(Arc<Mutex<Option<Vector3<f64>>>>);

/// A non-finite point was offered to a [`SharedPoint`].
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("point ({x}, {y}, {z}) mm is not finite")]
pub struct NonFinitePoint {
    /// x, mm.
    pub x: f64,
    /// y, mm.
    pub y: f64,
    /// z, mm.
    pub z: f64,
}

impl SharedPoint {
    /// A cell holding `p` (mm; a non-finite `p` is stored as `None`).
    pub fn new(p: Option<Vector3<f64>>) -> Self {
        let s = Self::default();
        let _ = s.set(p);
        s
    }

    /// Stores `p` (mm), or clears the cell with `None`. A non-finite point is refused and
    /// the cell is left unchanged.
    pub fn set(&self, p: Option<Vector3<f64>>) -> Result<(), NonFinitePoint> {
        if let Some(v) = p
            && !v.iter().all(|x| x.is_finite())
        {
            return Err(NonFinitePoint {
                x: v.x,
                y: v.y,
                z: v.z,
            });
        }
        // a writer that panicked cannot leave a torn Vector3 behind: take the value anyway
        *self.0.lock().unwrap_or_else(|e| e.into_inner()) = p;
        Ok(())
    }

    /// The current point, mm.
    pub fn get(&self) -> Option<Vector3<f64>> {
        *self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// A live marker as the nominal reference: its latest position; the origin of the
/// actuator frame if it was never set (the projection then brings it onto the workspace).
impl ReferenceSource for SharedPoint {
    fn position(&mut self, _t: f64) -> Vector3<f64> {
        self.get().unwrap_or_else(Vector3::zeros)
    }
}

/// A live obstacle: present while the cell holds a point.
impl ObstacleSource for SharedPoint {
    fn position(&mut self, _t: f64) -> Option<Vector3<f64>> {
        self.get()
    }
}

/// What the chain made of one period: every stage, for the log and the live view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceSample {
    /// Time asked for, s.
    pub t: f64,
    /// The source's nominal reference `p_ref`, mm.
    pub nominal: Vector3<f64>,
    /// After obstacle blending, `p_mod`, mm (= `nominal` without an obstacle).
    pub modified: Vector3<f64>,
    /// After projection onto the workspace, `p_proj`, mm: what the controller gets.
    pub projected: Vector3<f64>,
    /// The obstacle `p_o`, mm, if there was one.
    pub obstacle: Option<Vector3<f64>>,
    /// The blend, if there was an obstacle (`L`, `w`, `n̂`, `p_safe`).
    pub blend: Option<Blend>,
}

impl ReferenceSample {
    /// `L`, mm, if there was an obstacle.
    pub fn distance(&self) -> Option<f64> {
        self.blend.map(|b| b.distance)
    }

    /// `w` (0 without an obstacle).
    pub fn weight(&self) -> f64 {
        self.blend.map_or(0.0, |b| b.weight)
    }
}

/// The chain source → obstacle blending → projection.
///
/// ```
/// use nalgebra::Vector3;
/// use softctl_core::reference::obstacle::ObstacleConfig;
/// use softctl_core::reference::chain::{ReferenceChain, SharedPoint};
/// use softctl_core::reference::workspace::HalfEllipsoid;
/// let ws = HalfEllipsoid::new(Vector3::new(0.0, 0.0, 173.0), Vector3::new(100.0, 100.0, 64.0)).unwrap();
/// let marker = SharedPoint::new(Some(Vector3::new(0.0, 0.0, 300.0))); // far above the dome
/// let obstacle = SharedPoint::new(None);
/// let mut chain = ReferenceChain::new(Box::new(marker.clone()))
///     .with_obstacle(Box::new(obstacle.clone()), ObstacleConfig::paper()).unwrap()
///     .with_workspace(ws);
/// let s = chain.reference(0.0, Some(&Vector3::new(0.0, 0.0, 230.0)));
/// assert!((s.projected - Vector3::new(0.0, 0.0, 237.0)).norm() < 1e-9);
/// obstacle.set(Some(Vector3::new(0.0, 0.0, 200.0))).unwrap(); // 30 mm below the tip
/// let s = chain.reference(0.02, Some(&Vector3::new(0.0, 0.0, 230.0)));
/// assert!(s.weight() > 0.9 && ws.contains(&s.projected));
/// ```
pub struct ReferenceChain<'a> {
    source: Box<dyn ReferenceSource + 'a>,
    obstacle: Option<(Box<dyn ObstacleSource + 'a>, ObstacleConfig)>,
    workspace: Option<HalfEllipsoid>,
    last_tip: Option<Vector3<f64>>,
}

impl std::fmt::Debug for ReferenceChain<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReferenceChain")
            .field("obstacle", &self.obstacle.as_ref().map(|(_, c)| c))
            .field("workspace", &self.workspace)
            .field("last_tip", &self.last_tip)
            .finish_non_exhaustive()
    }
}

impl<'a> ReferenceChain<'a> {
    /// A chain with only a source: no obstacle, no projection.
    pub fn new(source: Box<dyn ReferenceSource + 'a>) -> Self {
        Self {
            source,
            obstacle: None,
            workspace: None,
            last_tip: None,
        }
    }

    /// Adds the obstacle layer with radii `config` (validated).
    pub fn with_obstacle(
        mut self,
        obstacle: Box<dyn ObstacleSource + 'a>,
        config: ObstacleConfig,
    ) -> Result<Self, ObstacleError> {
        config.validate()?;
        self.obstacle = Some((obstacle, config));
        Ok(self)
    }

    /// Adds the projection onto `workspace`, last in the chain.
    pub fn with_workspace(mut self, workspace: HalfEllipsoid) -> Self {
        self.workspace = Some(workspace);
        self
    }

    /// Replaces the source (the live view switching between marker and trajectories).
    pub fn set_source(&mut self, source: Box<dyn ReferenceSource + 'a>) {
        self.source = source;
    }

    /// The obstacle radii, if the chain has an obstacle layer.
    pub fn obstacle_config(&self) -> Option<ObstacleConfig> {
        self.obstacle.as_ref().map(|(_, c)| *c)
    }

    /// The workspace projected onto, if any.
    pub fn workspace(&self) -> Option<&HalfEllipsoid> {
        self.workspace.as_ref()
    }

    /// Forgets the last measured tip.
    pub fn reset(&mut self) {
        self.last_tip = None;
    }

    /// The reference for time `t` (s), given the tip measured now (mm; `None` on a dropout).
    ///
    /// `L` uses the measured tip (the paper; [`DistanceFrom::MeasuredTip`]); on a dropout
    /// the last measured one, and before any measurement the nominal reference (where the
    /// tip is being sent). A non-finite measurement counts as a dropout. With
    /// [`DistanceFrom::Reference`], `L` uses the nominal reference.
    pub fn reference(&mut self, t: f64, tip: Option<&Vector3<f64>>) -> ReferenceSample {
        if let Some(p) = tip.filter(|p| p.iter().all(|v| v.is_finite())) {
            self.last_tip = Some(*p);
        }
        self.sample(t)
    }

    /// The reference the chain gives for a later time `t` (s) with what it knows now (the
    /// last measured tip for `L`), without taking a measurement: the preview a predictive
    /// controller tracks. For a trajectory it is exactly the reference that period will
    /// get without an obstacle; a live marker previews its current position.
    pub fn preview(&mut self, t: f64) -> Vector3<f64> {
        self.sample(t).projected
    }

    fn sample(&mut self, t: f64) -> ReferenceSample {
        // 1. source
        let nominal = self.source.position(t);
        // 2. obstacle blending (eq. (20) of Kumar & Barth)
        let (obstacle, blended) = match &mut self.obstacle {
            Some((src, config)) => match src.position(t) {
                Some(p_o) => {
                    let p = match config.distance_from {
                        DistanceFrom::MeasuredTip => self.last_tip.unwrap_or(nominal),
                        DistanceFrom::Reference => nominal,
                    };
                    (Some(p_o), Some(blend(config, &nominal, &p, &p_o)))
                }
                None => (None, None),
            },
            None => (None, None),
        };
        let modified = blended.map_or(nominal, |b| b.reference);
        // 3. projection onto the fitted half-ellipsoid (Fig. 2, Section IV-B)
        let projected = match &self.workspace {
            Some(ws) => ws.project(&modified),
            None => modified,
        };
        ReferenceSample {
            t,
            nominal,
            modified,
            projected,
            obstacle,
            blend: blended,
        }
    }
}

/// A closure `t ↦ p_ref(t)` (s → mm) as a source: a reference computed by the caller.
#[derive(Debug, Clone, Copy)]
pub struct FnSource<F>(pub F);

impl<F: FnMut(f64) -> Vector3<f64>> ReferenceSource for FnSource<F> {
    fn position(&mut self, t: f64) -> Vector3<f64> {
        (self.0)(t)
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // exact pass-through checks
mod tests {
    use super::*;
    use crate::reference::obstacle::R_IN;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn ws() -> HalfEllipsoid {
        HalfEllipsoid::new(
            Vector3::new(0.1, 1.1, 173.4),
            Vector3::new(102.0, 102.0, 64.0),
        )
        .unwrap()
    }

    #[test]
    fn a_trajectory_passes_through_unchanged_inside_the_workspace() {
        let path = Trajectory::from_path_csv("p.csv", "t,x,y,z\n0,0,0,210\n1,20,0,215\n").unwrap();
        let mut chain = ReferenceChain::new(Box::new(path.clone())).with_workspace(ws());
        for k in 0..60 {
            let t = k as f64 * 0.02;
            let s = chain.reference(t, None);
            assert_eq!(s.projected, path.position(t));
            assert_eq!(s.modified, s.nominal);
            assert!(s.obstacle.is_none() && s.blend.is_none());
        }
    }

    #[test]
    fn the_blend_happens_before_the_projection() {
        // obstacle right below the apex, tip just above it: p_safe = p_o + 25 ẑ lies above
        // the dome, so the projection must act on the blended point
        let apex = Vector3::new(0.1, 1.1, 173.4 + 64.0);
        let p_o = apex - Vector3::new(0.0, 0.0, 5.0);
        let marker = SharedPoint::new(Some(Vector3::new(0.1, 1.1, 200.0)));
        let mut chain = ReferenceChain::new(Box::new(marker))
            .with_obstacle(
                Box::new(SharedPoint::new(Some(p_o))),
                ObstacleConfig::paper(),
            )
            .unwrap()
            .with_workspace(ws());
        let tip = apex - Vector3::new(0.0, 0.0, 1.0);
        let s = chain.reference(0.0, Some(&tip));
        assert_eq!(s.weight(), 1.0);
        assert_relative_eq!(
            s.modified,
            p_o + Vector3::new(0.0, 0.0, R_IN),
            epsilon = 1e-9
        );
        assert!(!ws().contains(&s.modified));
        assert_eq!(s.projected, ws().project(&s.modified));
        assert!(ws().contains(&s.projected));
    }

    #[test]
    fn dropouts_use_the_last_measured_tip() {
        let p_o = Vector3::new(0.0, 0.0, 210.0);
        let mut chain = ReferenceChain::new(Box::new(SharedPoint::new(Some(Vector3::new(
            0.0, 0.0, 215.0,
        )))))
        .with_obstacle(
            Box::new(SharedPoint::new(Some(p_o))),
            ObstacleConfig::paper(),
        )
        .unwrap();
        // before any measurement: L from the nominal reference, 5 mm away
        assert_relative_eq!(chain.reference(0.0, None).distance().unwrap(), 5.0);
        let tip = Vector3::new(50.0, 0.0, 210.0);
        assert_relative_eq!(chain.reference(0.02, Some(&tip)).distance().unwrap(), 50.0);
        assert_relative_eq!(chain.reference(0.04, None).distance().unwrap(), 50.0);
        let nan = Vector3::new(f64::NAN, 0.0, 0.0);
        assert_relative_eq!(chain.reference(0.06, Some(&nan)).distance().unwrap(), 50.0);
    }

    #[test]
    fn clearing_the_live_obstacle_restores_the_nominal_reference() {
        let obstacle = SharedPoint::new(Some(Vector3::new(0.0, 0.0, 200.0)));
        let nominal = Vector3::new(0.0, 0.0, 215.0);
        let mut chain = ReferenceChain::new(Box::new(SharedPoint::new(Some(nominal))))
            .with_obstacle(Box::new(obstacle.clone()), ObstacleConfig::paper())
            .unwrap();
        let tip = Vector3::new(0.0, 0.0, 214.0);
        assert_ne!(chain.reference(0.0, Some(&tip)).projected, nominal);
        obstacle.set(None).unwrap();
        let s = chain.reference(0.02, Some(&tip));
        assert_eq!(s.projected, nominal);
        assert!(s.blend.is_none());
    }

    #[test]
    fn bad_radii_are_refused() {
        let e = ReferenceChain::new(Box::new(SharedPoint::default()))
            .with_obstacle(
                Box::new(SharedPoint::default()),
                ObstacleConfig {
                    r_in: 100.0,
                    r_out: 25.0,
                    ..ObstacleConfig::paper()
                },
            )
            .unwrap_err();
        assert!(matches!(e, ObstacleError::BadRadii { .. }));
    }

    fn point() -> impl Strategy<Value = Vector3<f64>> {
        (-400.0..400.0_f64, -400.0..400.0_f64, -100.0..500.0_f64)
            .prop_map(|(x, y, z)| Vector3::new(x, y, z))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]
        /// Whatever the marker, the obstacle and the measured tip, the reference handed to
        /// the controller lies in the half-ellipsoid.
        #[test]
        fn projected_references_never_leave_the_half_ellipsoid(
            marker in point(),
            obstacle in proptest::option::of(point()),
            tip in proptest::option::of(point()),
            r_in in 0.0..60.0_f64,
            gap in 1.0..150.0_f64,
            from_ref in any::<bool>(),
        ) {
            let ws = ws();
            let mut chain = ReferenceChain::new(Box::new(SharedPoint::new(Some(marker))))
                .with_obstacle(Box::new(SharedPoint::new(obstacle)), ObstacleConfig { r_in, r_out: r_in + gap, distance_from: if from_ref { DistanceFrom::Reference } else { DistanceFrom::MeasuredTip } })
                .unwrap()
                .with_workspace(ws);
            let s = chain.reference(0.0, tip.as_ref());
            prop_assert!(s.projected.iter().all(|v| v.is_finite()));
            prop_assert!(ws.contains(&s.projected), "{:?} left the workspace", s.projected);
            if let Some(b) = s.blend {
                prop_assert!((0.0..=1.0).contains(&b.weight));
            }
        }
    }
}
