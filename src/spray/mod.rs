//! Spray deposition: the gun's flux model and the film it leaves on a part's mesh along an
//! executed path.

mod cone_view;
mod deposition;
mod gun;
mod gun_body;
mod sweep;

pub use deposition::{
    ConeQuadrature, Deposition, PaintSurface, SpraySample, deposit, deposit_groups, face_to_vertex,
};
pub use cone_view::ConeView;
pub use gun::{ConeFlux, FluxProfile, SprayGun};
pub use gun_body::GunBody;
pub use sweep::SweepOptions;
