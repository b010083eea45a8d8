//! LiDAR geometry and the world grid shared by all mappers.
//!
//! * [`GridSpec`]: world bounds and cell indexing (the one place where the
//!   grid convention is defined).
//! * [`scan_to_points`]: the paper's Algorithm 1 and the preprocessing after
//!   it (labels, interpolation along rays, SE(2) pose transform).
//! * [`full_circle_angles`], [`fov_angles`]: ray-angle vectors.

mod grid;
mod scan;

pub use grid::{GridSpec, MAX_CELLS};
pub use scan::{
    check_ray_count, fov_angles, full_circle_angles, scan_to_points, AngleConvention, Pose, Scan,
    MAX_INTERPOLATION, MAX_RAYS,
};
