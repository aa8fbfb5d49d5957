//! A fixed pool of preallocated values passed between a real-time thread
//! and a consumer without locks or allocation: the same scheme as the
//! monitoring snapshots (`core/engine/src/monitor/mod.rs`), for values that
//! are not snapshots (a plant's frames).

/// The real-time side.
pub struct PoolTx<T> {
    free: rtrb::Consumer<Box<T>>,
    full: rtrb::Producer<Box<T>>,
    dropped: u64,
}

/// The consumer's side.
pub struct PoolRx<T> {
    free: rtrb::Producer<Box<T>>,
    full: rtrb::Consumer<Box<T>>,
}

/// `depth` values made by `make`, all free.
pub fn pool<T>(depth: usize, mut make: impl FnMut() -> T) -> (PoolTx<T>, PoolRx<T>) {
    let depth = depth.max(1);
    let (mut free_tx, free_rx) = rtrb::RingBuffer::new(depth);
    let (full_tx, full_rx) = rtrb::RingBuffer::new(depth);
    for _ in 0..depth {
        // Cannot fail: the ring has room for `depth`.
        let _ = free_tx.push(Box::new(make()));
    }
    (
        PoolTx {
            free: free_rx,
            full: full_tx,
            dropped: 0,
        },
        PoolRx {
            free: free_tx,
            full: full_rx,
        },
    )
}

impl<T> PoolTx<T> {
    /// Fill a free value with `fill` and hand it over; when none is free
    /// (the consumer is behind) count a drop. Never blocks or allocates.
    pub fn offer(&mut self, fill: impl FnOnce(&mut T)) -> bool {
        match self.free.pop() {
            Ok(mut v) => {
                fill(&mut v);
                // Cannot fail: at most `depth` boxes exist and this one came
                // out of `free`.
                self.full.push(v).is_ok()
            }
            Err(_) => {
                self.dropped += 1;
                false
            }
        }
    }

    /// Offers refused because no value was free.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

impl<T> PoolRx<T> {
    /// Call `f` on the oldest value handed over, then free it.
    pub fn with_next<R>(&mut self, f: impl FnOnce(&T) -> R) -> Option<R> {
        let v = self.full.pop().ok()?;
        let r = f(&v);
        let _ = self.free.push(v);
        Some(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_go_round_and_a_full_pool_drops() {
        let (mut tx, mut rx) = pool(2, || vec![0u32; 4]);
        assert!(tx.offer(|v| v[0] = 1));
        assert!(tx.offer(|v| v[0] = 2));
        assert!(!tx.offer(|v| v[0] = 3));
        assert_eq!(tx.dropped(), 1);
        assert_eq!(rx.with_next(|v| v[0]), Some(1));
        assert!(tx.offer(|v| v[0] = 4));
        assert_eq!(rx.with_next(|v| v[0]), Some(2));
        assert_eq!(rx.with_next(|v| v[0]), Some(4));
        assert_eq!(rx.with_next(|v| v[0]), None);
    }
}
