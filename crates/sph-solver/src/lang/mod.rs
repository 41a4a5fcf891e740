//! What the scene and experiment languages share: the KDL document within input limits
//! (`limits`), read helpers over it (`doc`), diagnostics with spans, codes and help
//! (`diagnostic`), the language-as-a-table types with "did you mean" and ranges (`schema`), and
//! the structural check of a document against its table (`check`). `scene::schema` and
//! `experiment::schema` are the two tables; each language's build then reads values that the
//! check has typed already.

pub mod check;
pub mod diagnostic;
pub mod doc;
pub mod limits;
pub mod read;
pub mod schema;

pub use diagnostic::{ErrorKind, LangError};
pub use diagnostic::{Problem, Sources};
pub use limits::read_limited;
pub use schema::Language;
