//! FHRR / spatial-semantic-pointer algebra (placeholder).
