//! furuta-plant
