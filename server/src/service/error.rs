//! Why a read was refused: the one error of the read side, which HTTP answers as 404, 422 or 500
//! and the pages render.

use crate::db::DbError;

/// One refused argument, by its name in the request.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    pub field: String,
    pub message: String,
}

/// Why a question has no answer.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("no robot {0:?}")]
    UnknownRobot(String),
    #[error("robot {0:?} has not reported its grid yet")]
    NoGrid(String),
    /// Arguments that cannot be answered, every one named.
    #[error("invalid arguments")]
    Invalid(Vec<Problem>),
    /// Stored rows whose sum is not a finite number (stored before plausible bounds existed).
    #[error(
        "the rows of {0} sum to a figure that is not a finite number: readings outside the plausible ranges were stored before they were checked; set them aside (POST /api/v1/robots/{{id}}/set-aside, audited) and ask again"
    )]
    NotFinite(String),
    #[error(transparent)]
    Db(#[from] DbError),
}

impl ReadError {
    /// A refusal of one argument.
    pub fn invalid(field: &str, message: impl Into<String>) -> ReadError {
        ReadError::Invalid(vec![Problem { field: field.to_owned(), message: message.into() }])
    }
}
