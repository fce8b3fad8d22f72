"""Coloured action noise: Gaussian sequences with power spectrum ``S(f) ~ 1 / f**beta`` for SAC-style exploration.

Eberhard, Hollenstein, Pinneri & Martius, "Pink Noise Is All You Need: Colored Noise Exploration in Deep Reinforcement
Learning" (ICLR 2023) replace the white Gaussian noise of an off-policy actor by *coloured* noise: ``beta = 0`` is
white noise (independent steps), ``beta = 2`` red/Brownian noise (a random walk, strongly correlated in time), and
pink noise, ``beta = 1``, sits between them; the paper finds it a good default. At every step the noise is (about,
see below) a standard Gaussian, so it takes the place of ``eps`` in ``a = mean + std * eps``; pink-noise-rl's SAC
keeps the Gaussian policy's density for its losses.

Sequences are made as in the ``colorednoise`` package (Timmer & Koenig 1995, ``powerlaw_psd_gaussian``), which the
paper's ``pink-noise-rl`` builds on, with the same normalisation, so the statistics of the two generators match:

* Fourier coefficients at the ``rfftfreq(T)`` frequencies ``f_k = k / T``, real and imaginary part each Gaussian with
  std ``f_k ** (-beta / 2)``; below the low-frequency cutoff ``fmin`` (mapped to ``max(fmin, 1 / T)``) the amplitude
  is that of the first frequency at or above it, so the spectrum is flat there and the zero-frequency (DC) term gets
  the amplitude of the cutoff.
* The DC term, and for even T the Nyquist term ``f = 1/2``, are real, with the real part's std times sqrt(2).
* ``y = irfft(coefficients, n=T) / sigma`` with ``sigma = 2 sqrt(sum_{k >= 1} w_k^2) / T``, ``w_k = f_k**(-beta/2)``,
  the last ``w`` halved for even T. ``sigma`` leaves the DC term out and, for even T, counts the Nyquist term at a
  quarter of its power. So a sequence's own sample variance (its mean, the DC term, removed) is 1 in expectation up
  to that Nyquist correction (1.0005 for white noise at T = 1000, 1.00007 for pink), while the marginal variance
  ``E[y_t^2]``, DC term included, is above 1: 2T / (2T - 3) = 1.0015 for white noise, 1.074 for pink and 1.304 for
  red noise (T = 1000, no cutoff); for red noise the DC term is the largest of the spectrum. The tests compare both
  statistics with ``colorednoise``'s own sequences.

One deviation: with ``fmin`` above every frequency (odd T and ``fmin > (T - 1) / (2T)``, e.g. ``fmin = 0.5``)
``colorednoise`` leaves the DC amplitude at ``0 ** (-beta / 2) = inf``; here every amplitude is then the highest
frequency's, i.e. white noise, as its docs promise for ``fmin = 0.5``.

Layout: a batch of sequences is ``[num_envs, T, action_dim]``, time in the middle, so that one environment step reads
``sequences[env, index[env], :]``, an ``[action_dim]`` row like the action it perturbs.

The per-environment process (:class:`ColouredNoiseState`, :func:`init`, :func:`next`) reads its sequence step by step
and replaces it, for that environment alone, at an episode start or once its T steps are used up.

* Reset rule: a fresh sequence at every episode start, so each episode's noise is one uncut sequence from its first
  step, independent of the previous episode, also when episodes of parallel environments end at different steps.
  ``pink-noise-rl`` (v2.0.1) differs: its ``ColoredNoiseProcess`` draws a new sequence only when the buffer is used
  up, and neither its Stable-Baselines3 classes (SB3's ``ActionNoise.reset`` is not overridden) nor its Tonic class
  reset it at an episode end, so its sequences run across episodes. Passing ``episode_start = False`` everywhere to
  :func:`next` gives that behaviour.
* T: the caller chooses it; pink-noise-rl's default, which we follow, is the episode length (the time limit), so a
  sequence covers a whole episode and its lowest frequency is one period per episode. A shorter T cuts episodes into
  independent pieces and removes the correlations longer than T.
* ``fmin`` (default 0, i.e. 1 / T): the longest period with extra power is ``1 / fmin`` steps (pink-noise-rl's
  ``max_period``); below it the spectrum is flat.

Everything here is a pure function over arrays, usable inside ``jit`` and ``lax.scan``. ``beta``, T and ``fmin`` are
static Python numbers (configuration), checked on the host; the per-frequency amplitudes they define are computed once
by :func:`fourier_amplitudes` and carried in the state.
"""

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class ColouredNoiseState(NamedTuple):
    """The coloured-noise process of every environment (leading axis num_envs).

    sequences: [num_envs, T, action_dim] float32, each environment's current noise sequence.
    index: [num_envs] int32, the step of its sequence the environment reads next (T: used up).
    amplitude: [2, T // 2 + 1] float32, std of the real (row 0) and imaginary (row 1) Fourier coefficients of a fresh
      sequence, normalisation included (:func:`fourier_amplitudes`); the same for every environment, never changed.
    """

    sequences: jax.Array
    index: jax.Array
    amplitude: jax.Array


def fourier_amplitudes(beta: float, length: int, fmin: float = 0.0) -> np.ndarray:
    """The std of each Fourier coefficient of a normalised 1/f**beta sequence, as ``colorednoise`` builds it.

    Args:
      beta: spectral exponent, >= 0 (0 white, 1 pink, 2 red).
      length: T, the sequence length, >= 2.
      fmin: low-frequency cutoff in [0, 0.5] (cycles per step); the spectrum is flat below ``max(fmin, 1 / T)``.

    Returns:
      [2, T // 2 + 1] float32: row 0 the real parts' std, row 1 the imaginary parts' std, at frequencies
      ``rfftfreq(T)``, divided by the normaliser ``sigma`` (module docstring) so that ``irfft(..., n=T)`` of such
      coefficients has (about) unit variance.

    Raises:
      ValueError: naming the field, if beta, length or fmin is out of range.
    """
    beta, length, fmin = _checked(beta, length, fmin)
    freqs = np.fft.rfftfreq(length)
    cutoff = max(fmin, 1.0 / length)
    ix = min(int(np.sum(freqs < cutoff)), len(freqs) - 1)  # first frequency at or above the cutoff (>= 1)
    freqs[:ix] = freqs[ix]
    scale = freqs ** (-beta / 2.0)

    w = scale[1:].copy()
    w[-1] *= (1 + length % 2) / 2.0  # the Nyquist term f = 1/2 (even T) counted at half amplitude
    sigma = 2.0 * np.sqrt(np.sum(w**2)) / length

    real = scale.copy()
    imag = scale.copy()
    real[0] *= math.sqrt(2.0)  # the DC term is real
    imag[0] = 0.0
    if length % 2 == 0:  # so is the Nyquist term of an even-length sequence
        real[-1] *= math.sqrt(2.0)
        imag[-1] = 0.0
    return (np.stack([real, imag]) / sigma).astype(np.float32)


def coloured_sequences(
    key: jax.Array, beta: float, shape: tuple[int, int], length: int, fmin: float = 0.0
) -> jax.Array:
    """Independent Gaussian 1/f**beta sequences along time, normalised as ``colorednoise`` normalises them.

    Args:
      key: PRNG key.
      beta: spectral exponent, >= 0; 0 gives white noise.
      shape: (num_envs, action_dim), one independent sequence per entry.
      length: T, steps per sequence, >= 2.
      fmin: low-frequency cutoff in [0, 0.5], as in :func:`fourier_amplitudes`.

    Returns:
      [num_envs, T, action_dim] float32 (time in the middle).
    """
    amplitude = jnp.asarray(fourier_amplitudes(beta, length, fmin))
    return _draw(key, amplitude, shape, length)


def init(
    key: jax.Array, num_envs: int, action_dim: int, length: int, beta: float, fmin: float = 0.0
) -> ColouredNoiseState:
    """A fresh process: every environment holds a new sequence and reads it from its first step.

    Args:
      key: PRNG key.
      num_envs, action_dim: the batch of sequences, [num_envs, T, action_dim].
      length: T, steps per sequence; use the episode length (time limit), pink-noise-rl's choice (module docstring).
      beta: spectral exponent, >= 0 (1 is pink noise).
      fmin: low-frequency cutoff in [0, 0.5]; 0 means 1 / T.
    """
    for name, value in (("num_envs", num_envs), ("action_dim", action_dim)):
        if int(value) != value or value < 1:
            raise ValueError(f"coloured noise {name} must be a positive integer (got {value!r})")
    amplitude = jnp.asarray(fourier_amplitudes(beta, length, fmin))
    return ColouredNoiseState(
        sequences=_draw(key, amplitude, (num_envs, action_dim), length),
        index=jnp.zeros((num_envs,), jnp.int32),
        amplitude=amplitude,
    )


def next(state: ColouredNoiseState, key: jax.Array, episode_start: jax.Array) -> tuple[ColouredNoiseState, jax.Array]:
    """One environment step of every environment's noise: the state after it and the noise to use.

    An environment whose step is an episode start, or whose sequence is used up (``index == T``), first gets a fresh
    sequence, drawn for it alone, and reads its step 0; every other environment reads the next step of its sequence.

    Cost: fresh sequences are drawn for *all* environments ([num_envs, T, action_dim] Gaussians and an irfft, about
    ``num_envs * action_dim * T log T`` work) and kept per environment with ``jnp.where``, because shapes in a compiled
    program are fixed. The draw sits in a ``lax.cond`` on "any environment needs one", so a step where none does costs
    only the gather; under ``vmap`` of this function the cond turns into a select and the draw runs every step. How
    often some environment needs one: once every T steps when all episodes start together and last T steps; with N
    environments whose episodes end at scattered steps, at a fraction of about ``1 - exp(-N / T)`` of the steps
    (nearly every step once N >> T). The state holds ``num_envs * T * action_dim`` floats (24 MB for 1000 x 1000 x 6).

    Args:
      state: the process before the step.
      key: PRNG key for this step (used only if some environment gets a fresh sequence).
      episode_start: [num_envs] bool, this step is the first of an episode for that environment.

    Returns:
      (state after the step, noise [num_envs, action_dim] float32).
    """
    num_envs, length, action_dim = state.sequences.shape
    need = jnp.asarray(episode_start, bool) | (state.index >= length)
    sequences = jax.lax.cond(
        jnp.any(need),
        lambda: jnp.where(
            need[:, None, None], _draw(key, state.amplitude, (num_envs, action_dim), length), state.sequences
        ),
        lambda: state.sequences,
    )
    index = jnp.where(need, 0, state.index).astype(jnp.int32)
    noise = jnp.take_along_axis(sequences, index[:, None, None], axis=1)[:, 0, :]
    return ColouredNoiseState(sequences=sequences, index=index + 1, amplitude=state.amplitude), noise


def _draw(key: jax.Array, amplitude: jax.Array, shape: tuple[int, int], length: int) -> jax.Array:
    """[num_envs, T, action_dim] sequences from Gaussian Fourier coefficients of std ``amplitude`` ([2, T // 2 + 1])."""
    num_envs, action_dim = shape
    parts = jax.random.normal(key, (2, num_envs, amplitude.shape[1], action_dim), jnp.float32)
    parts = parts * amplitude[:, None, :, None]
    return jnp.fft.irfft(jax.lax.complex(parts[0], parts[1]), n=length, axis=1).astype(jnp.float32)


def _checked(beta: float, length: int, fmin: float) -> tuple[float, int, float]:
    """The three spectrum settings as Python numbers; ValueError naming the field if one is out of range."""
    if not (isinstance(beta, int | float | np.number) and math.isfinite(beta) and beta >= 0):
        raise ValueError(f"coloured noise beta must be a finite number >= 0 (got {beta!r})")
    if not (isinstance(length, int | np.integer) and not isinstance(length, bool) and length >= 2):
        raise ValueError(f"coloured noise length (sequence length T) must be an integer >= 2 (got {length!r})")
    if not (isinstance(fmin, int | float | np.number) and 0.0 <= fmin <= 0.5):
        raise ValueError(f"coloured noise fmin must be in [0, 0.5] cycles per step (got {fmin!r})")
    return float(beta), int(length), float(fmin)
