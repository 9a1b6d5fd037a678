//! Soft actor-critic with an LSTM observation embedder.
