"""Counter-based Gaussian noise: sample k of stream ``seed`` is a pure function of (seed, k).

    CounterGaussian(size).sample(seed, k)      # the k-th unit Gaussian (size,) of stream seed

The samples come in blocks of ``BLOCK`` ticks: block b of stream ``seed`` is
``standard_normal((BLOCK, size))`` of a Philox-4×64 generator whose key is a hash of the
seed (``SeedSequence(seed)``, so that any seed ≥ 0, however large, gives its own key) and
whose counter starts at b·2⁶⁴, so no two blocks ever share counter values. Sample k is row
k mod BLOCK of block k // BLOCK: it depends on (seed, k) alone, not on how many samples were
drawn before, nor on the order, and the same (seed, k) gives the same numbers bit for bit.
A generator is made once per block (one per BLOCK ticks), not once per sample (which cost
17–25 µs); a sample is then a row of the cached block. docs/performance.md has the numbers.

``GaussianNoise`` (the Drake system) is built on it; any other system that needs noise per
tick (a state-noise sensor, …) should hold its own ``CounterGaussian`` and call
``sample_into(seed, k, out)`` from its discrete update.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from drake_quad.io import validation as v

__all__ = ["BLOCK", "CounterGaussian", "GaussianNoise", "gaussian_sample"]

BLOCK = 256  # samples per generator: 256 ticks of 0.1 s (25.6 s of flight) per block


def _stream_key(seed: int, stream: int = 0) -> np.ndarray:
    """The 128-bit Philox key of stream ``seed`` (a hash: distinct seeds, distinct keys); a
    ``stream`` > 0 gives an independent child stream of the same seed (SeedSequence's spawn key),
    for systems that share one scenario seed."""
    spawn_key = (int(stream),) if stream else ()
    return np.random.SeedSequence(int(seed), spawn_key=spawn_key).generate_state(2, np.uint64)


class CounterGaussian:
    """Unit Gaussian samples of length ``size`` keyed by (seed, k); see the module docstring.

    Keeps the last block it made (a cache of a pure function: any number of contexts or
    seeds may share one instance; they only cost a new block when they alternate).
    """

    __slots__ = ("size", "stream", "_seed", "_key", "_block_index", "_block")

    def __init__(self, size: int = 3, *, stream: int = 0):
        self.size = v.positive_int("size", size)
        self.stream = v.positive_int("stream", stream, minimum=0)
        self._seed, self._key, self._block_index, self._block = None, None, None, None

    def block(self, seed: int, b: int) -> np.ndarray:
        """Block b of stream ``seed``: (BLOCK, size) unit Gaussians, read-only."""
        if seed != self._seed:
            self._seed, self._key, self._block_index = seed, _stream_key(seed, self.stream), None
        if b != self._block_index:
            counter = np.array([0, b, 0, 0], dtype=np.uint64)  # b·2⁶⁴: blocks never overlap
            rng = np.random.Generator(np.random.Philox(key=self._key, counter=counter))
            block = rng.standard_normal((BLOCK, self.size))
            block.setflags(write=False)
            self._block_index, self._block = b, block
        return self._block

    def row(self, seed: int, k: int) -> np.ndarray:
        """Sample k of stream ``seed`` as a read-only view into the cached block (valid until
        another block is made)."""
        b, i = divmod(k, BLOCK)
        return self.block(seed, b)[i]

    def sample(self, seed: int, k: int) -> np.ndarray:
        """Sample k of stream ``seed``, (size,), a new array."""
        return self.row(seed, k).copy()

    def sample_into(self, seed: int, k: int, out: np.ndarray) -> None:
        """Write sample k of stream ``seed`` into ``out`` (size,)."""
        out[:] = self.row(seed, k)


_SHARED: dict[int, CounterGaussian] = {}


def gaussian_sample(seed: int, k: int, size: int = 3) -> np.ndarray:
    """The k-th unit Gaussian sample (size,) of stream ``seed``: a pure function of (seed, k, size)."""
    gen = _SHARED.get(size)
    if gen is None:
        gen = _SHARED[size] = CounterGaussian(size)
    return gen.sample(int(seed), int(k))


class GaussianNoise(LeafSystem):
    """Seeded unit Gaussian noise, a new sample every ``period`` (held in between).

    .. pydrake_system::

        name: GaussianNoise
        output_ports:
        - v

    Why not Drake's RandomSource: it draws with an unrestricted update, which Drake
    applies before the tick's discrete updates, so the controller of tick k would see
    a sample that the tick-k log does not show. Here the sample is discrete state
    updated with the other discrete states: tick k sees and logs sample k.

    Sample k is ``gaussian_sample(seed, k)`` (``CounterGaussian``: a counter-based
    generator, one Philox block per 256 samples), so a flight is reproducible from
    (seed, k) alone, whatever else runs. The seed is a parameter of the context
    (an abstract one holding the Python int, so that every seed, however large,
    stays exact; a numeric parameter is a double and would merge seeds above 2⁵³):
    ``set_seed(context, seed)`` re-seeds and restarts the stream.

    Discrete state: the sample index k (one group) and sample k (another, which the
    output port publishes directly).

    Output ports:
        v (size): the current unit sample.
    """

    __slots__ = ()  # one __dict__, so that the garbage collector can free it (see _systems.py)

    def __init__(self, size: int = 3, *, period: float, seed: int = 0):
        super().__init__()
        self.size, self._seed0 = size, v.positive_int("seed", seed, minimum=0)
        self._generator = CounterGaussian(size)
        self._seed_idx = self.DeclareAbstractParameter(AbstractValue.Make(self._seed0))
        self._count_idx = self.DeclareDiscreteState(1)  # k
        self._sample_idx = self.DeclareDiscreteState(self._generator.sample(self._seed0, 0))
        self.DeclareStateOutputPort("v", self._sample_idx)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def get_output_port_v(self):
        return self.GetOutputPort("v")

    def _update(self, context, discrete_state):
        seed = context.get_abstract_parameter(self._seed_idx).get_value()
        k = int(context.get_discrete_state(self._count_idx).GetAtIndex(0)) + 1
        discrete_state.get_mutable_vector(self._count_idx).SetAtIndex(0, k)
        discrete_state.get_mutable_vector(self._sample_idx).SetFromVector(self._generator.row(seed, k))

    def set_seed(self, context, seed: int) -> None:
        """Re-seed this system's ``context`` and restart its stream at sample 0."""
        seed = v.positive_int("seed", seed, minimum=0)
        context.get_mutable_abstract_parameter(self._seed_idx).set_value(seed)
        context.get_mutable_discrete_state(self._count_idx).SetFromVector([0.0])
        context.get_mutable_discrete_state(self._sample_idx).SetFromVector(self._generator.row(seed, 0))
