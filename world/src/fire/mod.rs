//! Fire dynamics: how a wildfire front grows under uniform fuel and wind.
//!
//! Two representations of one physical model (`docs/design.md` §3), chosen per task:
//! - [`grid::FireGrid`]: cells, each burning cell a Huygens point source; what the suppress
//!   task needs, because UAVs put out individual cells.
//! - [`envelope::EnvelopeFront`]: Richards' (1990) elliptical envelope on a vertex polygon
//!   (the model inside FARSITE); what the track task needs, because it fits an ellipse to a
//!   smooth front.
//!
//! Both take their rates of spread from [`spread::SpreadRates`], so the two agree on the
//! closed-form ellipse a point ignition grows into.

pub mod envelope;
pub mod grid;
pub mod spread;

pub use envelope::EnvelopeFront;
pub use grid::{CellState, FireGrid};
pub use spread::{SpreadRates, length_to_breadth};
