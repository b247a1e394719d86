//! The integrator: point-mass links (masses at the pins, so I = m p²/4),
//! two sprockets on revolute joints, IMPACT contact with the two-arc tooth
//! profile and regularised Coulomb friction. Structure of arrays; one fixed
//! step; every sum in a fixed order, so the same inputs give the same bits.
//!
//! Links are point masses at the pins here, or rigid bodies (rigid.rs);
//! both share the contact code and the channels' bookkeeping.
//!
//! Two integrators share the force code: symplectic Euler (explicit, the
//! straightforward build) and IMEX, where the links' longitudinal dampers
//! are implicit (a cyclic block-tridiagonal solve per step, O(N)) so the
//! step is no longer bound by c_tx (docs/multibody.md §5).
//!
//! One concern a file: `sprocket`, `forces` (links and joints), `contact`
//! (roller–tooth contact and its friction), `smooth` (the regularised steps
//! the friction laws share), `integrator` (the explicit and IMEX steps),
//! `tridiag` (the IMEX dampers' cyclic tridiagonal solve), `channels` (the
//! loss powers), `law` (the contact constants), `state` (the state). This
//! file only names them. What the rigid-link step uses
//! is `pub(in crate::model::multibody)`, as `pub(super)` reached it from
//! one file.

mod channels;
mod contact;
mod forces;
mod integrator;
mod law;
mod smooth;
mod sprocket;
mod state;
mod tridiag;

pub use channels::Channels;
pub(super) use contact::implicit_coulomb;
pub use integrator::Integrator;
pub use law::ContactLaw;
pub use smooth::{smooth_sign, step};
pub use sprocket::Sprocket;
pub use state::{Sim, Snapshot};
