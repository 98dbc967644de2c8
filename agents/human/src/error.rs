//! Errors of the human role's work with recordings: reading a recipe's trials (the readers'
//! [`IoError`]) or decoding them (the decoder's [`DecoderError`]), with the message of each.

use copilot_decoder::DecoderError;
use copilot_eeg_files::IoError;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum HumanError {
    #[error(transparent)]
    Decoder(#[from] DecoderError),
    #[error(transparent)]
    Io(#[from] IoError),
}

impl From<copilot_protocol::artifact::ArtifactError> for HumanError {
    fn from(e: copilot_protocol::artifact::ArtifactError) -> HumanError {
        HumanError::Decoder(e.into())
    }
}
