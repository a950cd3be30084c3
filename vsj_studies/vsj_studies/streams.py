"""One random stream per run of a batch, so that a run's draws are its own.

Run i of a batch seeded with `seed` draws `purpose` (NOISE, LATE, DELAY) from

    numpy.random.default_rng(SeedSequence(seed, spawn_key=(i, purpose)))

which is `SeedSequence(seed).spawn(N)[i].spawn(2)[purpose]`: independent streams, and run
i's draws are the same whatever N is, whichever other runs share its process, and whether
other runs stopped early. A process builds the generators of its own runs only, so the cost
of the draws grows with its own share of the runs.
"""
import numpy as np

NOISE, LATE, DELAY = 0, 1, 2   # purposes (the second spawn level)
BLOCK_VALUES = 1 << 22      # values drawn per refill, over all runs (32 MB of float64)


def run_generator(seed, run, purpose):
    """The random generator of one run.

    Parameters
    ----------
    seed : int
        The batch's seed (BatchSpec.noise_seed or late_seed).
    run : int
        Index of the run in the batch.
    purpose : int
        NOISE or LATE.

    Returns
    -------
    numpy.random.Generator
        default_rng(SeedSequence(seed).spawn(N)[run].spawn(2)[purpose]).
    """
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(run), purpose)))


class RunDraws:
    """Per-step draws of `width` values for each of a set of runs, from their own streams.

    Parameters
    ----------
    seed, purpose : int
        As in `run_generator`.
    runs : sequence of int
        Indices in the batch of the runs drawn for (row j of a draw is run runs[j]).
    width : int
        Values per run and step.
    draw : str
        The numpy Generator method: 'standard_normal' or 'random'.
    steps : int
        The most steps that will be drawn (bounds the block).

    Notes
    -----
    Draws are made in blocks of steps (one call per run and block, at most BLOCK_VALUES
    values per block); a generator's stream does not depend on how it is cut into calls, so
    the draws do not depend on the block size.
    """

    def __init__(self, seed, runs, purpose, width, draw, steps):
        self._gens = [run_generator(seed, i, purpose) for i in np.asarray(runs).tolist()]
        self._width = int(width)
        self._draw = draw
        self._block = max(1, min(int(steps), BLOCK_VALUES // max(1, len(self._gens) * width)))
        self._buf = None
        self._pos = self._block

    def next(self):
        """(m, width) draws of the next step."""
        if self._pos == self._block:           # a new block (earlier draws stay valid)
            fill = np.empty((len(self._gens), self._block, self._width))
            for g, out in zip(self._gens, fill):
                getattr(g, self._draw)(out=out)
            self._buf = np.ascontiguousarray(fill.transpose(1, 0, 2))   # (block, m, width)
            self._pos = 0
        values = self._buf[self._pos]
        self._pos += 1
        return values

    def keep(self, rows):
        """Keep the runs at positions `rows` (in the order given)."""
        rows = np.asarray(rows)
        self._gens = [self._gens[j] for j in rows.tolist()]
        if self._buf is not None:
            self._buf = self._buf[:, rows]
