"""Channel impairments for tests and soak runs: random or bursty loss, bit errors."""

from __future__ import annotations

import numpy as np

__all__ = ["Impairment"]


class Impairment:
    """Packet loss (Bernoulli or Gilbert-Elliott bursts) and random bit errors.

    Parameters
    ----------
    loss : float
        Long-run fraction of packets lost, in [0, 1).
    burst : float
        Mean length of a loss burst in packets; 1 gives independent losses.  For
        ``burst > 1`` a two-state chain: good -> bad with probability
        ``loss / (burst (1 - loss))``, bad -> good with ``1 / burst``; every packet sent in
        the bad state is lost.
    ber : float
        Probability that each bit of a byte stream is flipped.
    seed : int
    """

    def __init__(self, loss: float = 0.0, burst: float = 1.0, ber: float = 0.0,
                 seed: int = 0) -> None:
        if not 0.0 <= loss < 1.0 or burst < 1.0 or not 0.0 <= ber < 1.0:
            raise ValueError("need 0 <= loss < 1, burst >= 1, 0 <= ber < 1")
        self.loss, self.burst, self.ber = float(loss), float(burst), float(ber)
        self.rng = np.random.default_rng(seed)
        self._bad = False
        self.stats = {"packets": 0, "lost": 0, "bytes": 0, "bit_flips": 0}

    def drop(self) -> bool:
        """Whether the next packet is lost."""
        self.stats["packets"] += 1
        if self.loss <= 0:
            return False
        if self.burst <= 1.0:
            lost = bool(self.rng.random() < self.loss)
        else:
            p_gb = self.loss / (self.burst * (1.0 - self.loss))
            if self._bad:
                self._bad = not (self.rng.random() < 1.0 / self.burst)
            else:
                self._bad = bool(self.rng.random() < p_gb)
            lost = self._bad
        self.stats["lost"] += lost
        return lost

    def corrupt(self, data: bytes) -> bytes:
        """``data`` with each bit flipped with probability ``ber``."""
        self.stats["bytes"] += len(data)
        if self.ber <= 0 or not data:
            return bytes(data)
        n_bits = 8 * len(data)
        n_flip = self.rng.binomial(n_bits, self.ber)
        if n_flip == 0:
            return bytes(data)
        pos = self.rng.choice(n_bits, size=n_flip, replace=False)
        arr = np.frombuffer(bytes(data), dtype=np.uint8).copy()
        np.bitwise_xor.at(arr, pos // 8, (1 << (pos % 8)).astype(np.uint8))
        self.stats["bit_flips"] += int(n_flip)
        return arr.tobytes()
