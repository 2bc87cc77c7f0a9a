//! Buffer pool: storage buffers come in size classes (4 per power of two, so at most 25 % waste)
//! and a dropped tensor's buffer goes back to its class for the next allocation of that class.
//! Reusing a buffer as the output of a later op in the same encoder is safe (queue order).

use std::collections::HashMap;

/// Usage flags every pooled buffer has, so any buffer can serve any tensor.
pub(crate) const STORAGE_USAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);

/// Idle buffers kept per size class; more are released. Uploads (`Tensor::from_slice`) always
/// create fresh buffers that come back here when dropped, so without a cap a loop that uploads
/// every step (PPO rollouts) grew the pool without bound (12 GB after 40 minutes).
const MAX_IDLE_PER_CLASS: usize = 32;

/// Smallest buffer we create, in bytes.
const MIN_BYTES: u64 = 256;

/// Idle buffers by size class (bytes).
#[derive(Default)]
pub(crate) struct BufferPool {
    idle: HashMap<u64, Vec<wgpu::Buffer>>,
}

/// Rounds `bytes` up to its size class: 2^k, 1.25·2^k, 1.5·2^k or 1.75·2^k, at least 256. Every
/// class is a multiple of 64 bytes, so a tensor's buffer holds whole 16-byte texels: the CPU
/// adapters' texture kernels store the last texel whole, its values past the tensor in padding.
pub(crate) fn size_class(bytes: u64) -> u64 {
    let bytes = bytes.max(MIN_BYTES);
    let pow = 1u64 << (63 - bytes.leading_zeros());
    if pow == bytes {
        return bytes;
    }
    let quarter = pow / 4;
    pow + quarter * (bytes - pow).div_ceil(quarter)
}

impl BufferPool {
    /// Takes an idle buffer of exactly `class` bytes, if any.
    pub(crate) fn take(&mut self, class: u64) -> Option<wgpu::Buffer> {
        self.idle.get_mut(&class).and_then(Vec::pop)
    }

    /// Returns a buffer to its class (or releases it when the class already holds
    /// [`MAX_IDLE_PER_CLASS`] idle buffers).
    pub(crate) fn give_back(&mut self, buffer: wgpu::Buffer) {
        let idle = self.idle.entry(buffer.size()).or_default();
        if idle.len() < MAX_IDLE_PER_CLASS {
            idle.push(buffer);
        }
    }

    /// (idle buffers, idle bytes).
    pub(crate) fn stats(&self) -> (usize, u64) {
        self.idle.iter().fold((0, 0), |(n, b), (class, v)| (n + v.len(), b + class * v.len() as u64))
    }

    pub(crate) fn clear(&mut self) {
        self.idle.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::size_class;

    #[test]
    fn size_classes_round_up_with_at_most_a_quarter_waste() {
        assert_eq!(size_class(1), 256);
        assert_eq!(size_class(256), 256);
        assert_eq!(size_class(257), 320);
        assert_eq!(size_class(320), 320);
        assert_eq!(size_class(321), 384);
        assert_eq!(size_class(1000), 1024);
        assert_eq!(size_class(1025), 1280);
        for bytes in [300u64, 777, 4097, 1 << 20, (1 << 20) + 1, 123_456_789] {
            let c = size_class(bytes);
            assert!(c >= bytes && (c as f64) <= bytes as f64 * 1.25 + 1.0, "{bytes} -> {c}");
            assert_eq!(size_class(c), c, "a class maps to itself");
            assert_eq!(c % 64, 0, "{bytes} -> {c}: not whole 16-byte texels");
        }
    }
}
