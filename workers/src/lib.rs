//! The generation pipeline (scene analysis, retrieval, pose, refinement) and the queue consumer.
