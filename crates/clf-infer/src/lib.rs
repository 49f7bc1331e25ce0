//! Preprocessing, gradient-boosted trees, CNN-FiLM on tract and the contact cascade.
