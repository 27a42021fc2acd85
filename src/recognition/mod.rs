//! Recognition from touch (Section III-A): Alg. 1 augmentation, Triangle-Net descriptors and
//! inference, and scaled registration against the support set.
