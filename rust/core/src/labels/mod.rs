//! What an action *is*: its layout, its hard primitive label (Eq. 2), its soft
//! distribution over primitives (Def. 3.2) and the guidance loss built on it.

pub mod agreement;
pub mod layout;
pub mod primitive;
pub mod scores;
pub mod soft;
