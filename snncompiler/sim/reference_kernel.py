r"""The reference simulator's inner loop: numba kernels over flat integer arrays.

One call of :func:`run_sample` runs one sample through all steps; :func:`run_step` is one
step of it, which :mod:`snncompiler.sim.session` calls one at a time. It works only where events
are (the asynchronous execution of the paper). Compartments are grouped in *blocks* of
``2^BLOCK_BITS`` consecutive global ids; ``pending`` is a bitmap of the blocks to advance.
At each step ``t``:

1. **Gather** (:func:`gather_messages`): every input arrival injected at ``t - 1`` and every
   spike emitted at ``t - 1`` becomes a message ``(input axon, count k)`` through its routes.
2. **Deliver** (:func:`deliver`): each message adds :math:`k \cdot w_s` to
   ``q[base_a + o_s]`` for each synapse ``s`` of its axon's list (``w_s = W_s 2^{6 + e_L}``,
   precomputed at load). A list is stored as *runs*, stretches whose offsets go up by one
   (a dense list is one run; DodgeNet's others are a few runs of 16-64): each run is one
   contiguous, vectorized slice addition. Then, per block a run reaches, the bits of the
   compartments it reached are set in the block's *hit* word and the block in ``pending``:
   no per-synapse bookkeeping. A run of at most ``SHORT_RUN`` compartments (nearly all of
   DodgeNet's) sets its three blocks' words without a branch (:func:`_short_run_blocks`: a
   loop's mispredicted branches cost 5% of an inference). A *joined* axon (one message for
   a compartment whose output axons were each one run: a layer split over cores,
   ``reference_flat._join_routes``) adds its values, stored in a row, as its *parts* in
   turn, each counted on its own core: DodgeNet's fc1 input is one message of 512 values
   per spike instead of 10 of about 51 (28% less CPU per inference, ``bench_kernel_ab.py``).
3. **Advance** (:func:`advance_blocks`): the pending blocks, in increasing order (the memory
   streams stay sequential), are cleared from the bitmap and advanced whole: each of their
   compartments goes through :func:`advance` (the arithmetic of
   :func:`snncompiler.sim.compartment.compartment_step`, written per compartment;
   ``tests/test_reference_sim.py`` checks it value by value at the wrap and clip limits).
   Each block is cut into *segments* sharing all constants, read as scalars.
   One neither hit nor *live* is at rest with ``q = 0`` and not always active, so its update
   returns rest and changes nothing: computing it anyway keeps the loop free of branches
   (it vectorizes), and only the hit or live compartments are counted as updates.
4. **Retire**: a compartment back at rest (``u = v = 0``, no refractory count) stops being
   live (its bit in the block's *live* word) unless it is *always active* (a bias, or a
   clip range or threshold for which rest is not a fixed point); a block holding a live
   compartment is pending again for ``t + 1``.

**Synaptic delays**: ``q``, ``hit``, ``pending`` are rings (:mod:`.delay_rows`); step ``t``
works in slot ``t mod ring_slots``, a message of delay ``d`` goes to ``(t + d) mod ring_slots``.

A compartment at rest with no input is never touched by steps 2-4 unless a block neighbour
is active, so the cost is proportional to synapses traversed plus the compartments of the
active blocks: activity, not network size times steps, and the result is bit-exact.

**int32 state is exact.** ``q`` is accumulated in int32 with wrap-around: every addition is
exact modulo :math:`2^{32}`, and :math:`2^{input\_bits + 1}` divides :math:`2^{32}`
(``reference_flat`` checks ``input_bits <= 31``), so wrapping the int32 sum to ``input_bits``
plus sign in :func:`advance` gives the same value as wrapping the exact sum. ``u`` is stored
after its wrap to ``current_bits`` plus sign (checked ``<= 30``), ``v`` after its clip to
``[vmin, vmax]`` (checked to lie in int32), both in one int64 word per compartment
(``uv = u * 2^32 + (v mod 2^32)``, :func:`_pack`: one load and one store per update); the
refractory count is at most ``refractDelay`` (stored in the type of ``net.refract``, which
holds every delay); products such as ``u * mult_u`` are formed in int64 in :func:`advance`.

**Memory traffic** sets the speed: all load-time arrays are in the narrowest integer type
that holds them (``reference_flat``), synapse values int8 for DodgeNet, axon rows 32 bytes.

Counters are accumulated into ``counters`` at the ``C_*`` positions (messages and hops per
spike come precomputed per compartment in ``net.spike_cost``); per step and core, synaptic
ops and updates go to ``core_work [T, n_cores, 2]`` (for the latency model).
"""

from __future__ import annotations

import numpy as np
from numba import njit

COUNTER_NAMES = ("steps", "synaptic_ops", "compartment_updates", "spikes", "input_spikes",
                 "input_messages", "messages_within_core", "messages_between_cores",
                 "messages_between_chips", "hops_east_west", "hops_north_south")
(C_STEPS, C_SYNOPS, C_UPDATES, C_SPIKES, C_INPUT_SPIKES, C_INPUT_MESSAGES, C_MSG_CORE,
 C_MSG_CHIP, C_MSG_BOARD, C_HOPS_EW, C_HOPS_NS) = range(len(COUNTER_NAMES))

#: Route kinds (``route_kind``): same core, another core of the same chip, another chip.
KIND_CORE, KIND_CHIP, KIND_BOARD = 0, 1, 2

#: ``log2`` of the compartments per block (module docstring): at most 5, so that a block's
#: live and hit bits, and a run's mask of them, fit one uint64 without a 64-bit shift.
#: 4 was measured slower on DodgeNet (per-block overhead), 5 is the best that fits.
BLOCK_BITS = 5

#: The longest run whose blocks :func:`_short_run_blocks` sets: one that starts at a block's
#: last compartment and reaches into the third block.
SHORT_RUN = 2 * (1 << BLOCK_BITS) + 1

#: Columns of ``net.axon_table``, one 32-byte int32 row per global input axon: its list's
#: synapses ``AXON_SYN_LO:AXON_SYN_HI``, inline its first run (synapses
#: ``AXON_SYN_LO:AXON_FIRST_HI`` to compartments ``AXON_TARGET`` onwards), the shift of its
#: list's values, its base and its other runs, rows ``AXON_RUN_LO:AXON_RUN_HI`` of
#: ``net.run`` (columns ``RUN_*``: a run's first synapse and first target offset from the
#: base; ``reference_flat``).
(AXON_SYN_LO, AXON_FIRST_HI, AXON_SYN_HI, AXON_TARGET, AXON_SHIFT, AXON_BASE, AXON_RUN_LO,
 AXON_RUN_HI) = range(8)
RUN_SYNAPSE, RUN_OFFSET = range(2)

#: Columns of ``net.segment``, one row per segment (:func:`advance_blocks`): its first
#: compartment and size, its constants, whether it is always active, its core position.
(SEG_FIRST, SEG_SIZE, SEG_MULT_U, SEG_MULT_V, SEG_BIAS, SEG_THRESHOLD, SEG_REFRACT, SEG_VMIN,
 SEG_VMAX, SEG_ALWAYS, SEG_CORE) = range(11)


_ONE = np.uint64(1)
#: The last compartment's position in a block.
_LAST = np.uint64((1 << BLOCK_BITS) - 1)
_SHORT_RUN = np.uint64(SHORT_RUN)
_LOW_32 = np.int64(0xFFFFFFFF)


@njit(cache=True)
def advance(u, v, r, q, mult_u, mult_v, bias, threshold, refract, vmin, vmax,
            decay_bits, input_bits, current_bits):
    """One compartment, one step: returns ``(u, v, r, spiked)`` (DESIGN section 3).

    ``q`` is this step's synaptic input, exact modulo ``2^(input_bits + 1)``; it is wrapped to
    ``input_bits`` here. Arithmetic is int64 whatever the argument types, and written with
    selects only, so a loop over compartments vectorizes.
    """
    u, v, r, q = np.int64(u), np.int64(v), np.int64(r), np.int64(q)
    half_in = np.int64(1) << input_bits
    half_cur = np.int64(1) << current_bits
    q = ((q + half_in) & ((half_in << 1) - 1)) - half_in
    du = (abs(u) * np.int64(mult_u)) >> decay_bits
    u = ((du if u >= 0 else -du) + q + half_cur) & ((half_cur << 1) - 1)
    u = u - half_cur
    u2 = ((u + np.int64(bias) + half_cur) & ((half_cur << 1) - 1)) - half_cur
    dv = (abs(v) * np.int64(mult_v)) >> decay_bits
    v = min(max((dv if v >= 0 else -dv) + u2, np.int64(vmin)), np.int64(vmax))
    v = np.int64(0) if r > 0 else v
    spiked = v > np.int64(threshold)
    v = np.int64(0) if spiked else v
    r = np.int64(refract) if spiked else r
    r = r - 1 if r > 0 else np.int64(0)
    return u, v, r, spiked


@njit(cache=True)
def deliver(n_messages, message_axon, message_count, net, q, hit, pending, core_step, slot):
    """Add each message's axon list ``count`` times into ``q`` (module docstring, step 2),
    in ring slot ``(slot + d) mod ring_slots`` for the row's delay ``d``.

    All work happens in this one loop over local arrays: a numba call taking arrays, or a
    view, costs reference counting per message (:func:`_add_run` is inlined). An axon's
    row holds its first run, so a one-run list (most) costs one row read before its values;
    a joined axon's parts (``net.part_*``) follow one another in its values.
    """
    table, run, syn_weight, comp_core = net.axon_table, net.run, net.syn_weight, net.comp_core
    part_ptr, part_target, part_size, part_core = (net.part_ptr, net.part_target, net.part_size,
                                                   net.part_core)
    axon_delay, n_slots, stride = net.axon_delay, net.ring_slots, np.uint64(net.ring_stride)
    for m in range(n_messages):
        axon, k = message_axon[m], message_count[m]
        syn_lo, target = table[axon, AXON_SYN_LO], table[axon, AXON_TARGET]
        scale = k << table[axon, AXON_SHIFT]
        ring = np.uint64(0) if n_slots == 1 else np.uint64((slot + axon_delay[axon]) % n_slots) * stride
        if part_ptr[axon] < part_ptr[axon + 1]:  # a joined axon: its parts, values in a row
            first_w = np.uint64(syn_lo)
            for p in range(part_ptr[axon], part_ptr[axon + 1]):
                size = np.uint64(part_size[p])
                core_step[part_core[p], 0] += k * np.int64(size)
                _add_run(q, hit, pending, syn_weight, scale, ring + np.uint64(part_target[p]),
                         first_w, size)
                first_w += size
            continue
        core_step[comp_core[target], 0] += k * (table[axon, AXON_SYN_HI] - syn_lo)
        _add_run(q, hit, pending, syn_weight, scale, ring + np.uint64(target), np.uint64(syn_lo),
                 np.uint64(table[axon, AXON_FIRST_HI] - syn_lo))
        base = ring + np.uint64(table[axon, AXON_BASE])
        for j in range(table[axon, AXON_RUN_LO], table[axon, AXON_RUN_HI]):
            first_w = run[j, RUN_SYNAPSE]
            _add_run(q, hit, pending, syn_weight, scale, base + np.uint64(run[j, RUN_OFFSET]),
                     np.uint64(first_w), np.uint64(run[j + 1, RUN_SYNAPSE] - first_w))


@njit(cache=True, inline="always")
def _add_run(q, hit, pending, syn_weight, scale, first_q, first_w, size):
    """``q[first_q + i] += scale * syn_weight[first_w + i]`` for ``i < size`` (vectorized:
    unsigned indices, no wrap-around checks), then the bits of the compartments reached in
    ``hit`` (one word per block) and their blocks in ``pending``."""
    block_bits = np.uint64(BLOCK_BITS)
    for i in range(size):
        q[first_q + i] += scale * syn_weight[first_w + i]
    if size <= _SHORT_RUN:
        _short_run_blocks(hit, pending, first_q, size)
        return
    last = first_q + size - _ONE  # a long run: not empty
    for b in range(first_q >> block_bits, (last >> block_bits) + _ONE):
        low = max(first_q, b << block_bits) - (b << block_bits)
        high = min(last, (b << block_bits) | _LAST) - (b << block_bits)
        hit[b] |= ((_ONE << (high - low + _ONE)) - _ONE) << low
        pending[b >> np.uint64(6)] |= _ONE << (b & np.uint64(63))


@njit(cache=True, inline="always")
def _short_run_blocks(hit, pending, first_q, size):
    """The hit bits and pending blocks of a run of ``size <= SHORT_RUN`` compartments from
    ``first_q``, without a branch: the run covers positions ``start:start + size`` of the
    three blocks from its first (``start = first_q mod 2^BLOCK_BITS``), and block ``w`` of
    them gets the bits ``[start - 32 w, start + size - 32 w)`` clipped to ``[0, 32)``; a block
    it misses gets none and is not set pending. The third block may lie past the last
    compartment: ``hit`` and ``pending`` have room for it (:func:`initial_state`)."""
    first_block = first_q >> np.uint64(BLOCK_BITS)
    start = np.int64(first_q & _LAST)
    end = start + np.int64(size)
    for w in range(3):
        reached = _low_bits(end - (w << BLOCK_BITS)) & ~_low_bits(start - (w << BLOCK_BITS))
        b = first_block + np.uint64(w)
        hit[b] |= reached
        pending[b >> np.uint64(6)] |= np.uint64(reached != 0) << (b & np.uint64(63))


@njit(cache=True, inline="always")
def _low_bits(n):
    """A uint64 with its ``clip(n, 0, 2^BLOCK_BITS)`` lowest bits set."""
    return (_ONE << np.uint64(min(max(n, 0), 1 << BLOCK_BITS))) - _ONE


@njit(cache=True)
def advance_blocks(net, state, regs, pending, spikes, core_step, slot):
    """Advance the pending blocks of ring slot ``slot`` one step (module docstring, steps
    3-4); returns ``(n_spikes, n_updates)``, ``spikes[:n_spikes]`` the compartments that spiked.

    ``state`` is ``(uv, r, q, live, hit)``, ``uv`` the packed ``u`` and ``v`` (:func:`_pack`),
    ``live`` one bit per compartment, a word per block; ``q``, ``hit``, ``pending`` are rings
    (module docstring): this step's slot is read and cleared, the blocks of the live
    compartments set pending in the next slot. A block is a few *segments*
    (``net.segment``, columns ``SEG_*``): runs of compartments that share all constants and
    a core, so the inner loop reads its constants as scalars.
    """
    uv, r, q, live, hit = state
    segment, block_segments = net.segment, net.block_segments
    decay_bits, input_bits, current_bits = regs
    stride = np.int64(net.ring_stride)
    words, blocks = stride >> (BLOCK_BITS + 6), stride >> BLOCK_BITS  # per slot
    after = (slot + 1) % net.ring_slots
    # This slot's views: the loop below is the one-slot loop, its indices shared by all arrays.
    q, hit = q[slot * stride:(slot + 1) * stride], hit[slot * blocks:(slot + 1) * blocks]
    here, pending = pending[slot * words:(slot + 1) * words], pending[after * words:(after + 1) * words]
    n_spikes = n_updates = 0
    for word in range(words):
        bits = here[word]
        here[word] = 0
        while bits:
            j = _lowest_bit(bits)
            bits &= bits - _ONE
            b = word * 64 + j
            block_first = b << BLOCK_BITS
            active, hit[b] = live[b] | hit[b], 0
            alive = fired = np.uint64(0)
            for s in range(block_segments[b], block_segments[b + 1]):
                first, size = np.uint64(segment[s, SEG_FIRST]), np.uint64(segment[s, SEG_SIZE])
                at = np.uint64(segment[s, SEG_FIRST] - block_first)
                mult_u, mult_v = segment[s, SEG_MULT_U], segment[s, SEG_MULT_V]
                bias, threshold = segment[s, SEG_BIAS], segment[s, SEG_THRESHOLD]
                refract, always = segment[s, SEG_REFRACT], segment[s, SEG_ALWAYS]
                vmin, vmax = segment[s, SEG_VMIN], segment[s, SEG_VMAX]
                for i in range(size):
                    c = first + i
                    packed = uv[c]
                    uc, vc, rc, spiked = advance(packed >> 32, np.int32(packed & _LOW_32), r[c],
                                                 q[c], mult_u, mult_v, bias, threshold, refract,
                                                 vmin, vmax, decay_bits, input_bits, current_bits)
                    uv[c], r[c], q[c] = _pack(uc, vc), rc, 0
                    keep = (uc != 0) | (vc != 0) | (rc != 0) | (always != 0)
                    alive |= np.uint64(keep) << (at + i)
                    fired |= np.uint64(spiked) << (at + i)
                in_segment = (_ONE << size) - _ONE  # size < 64: a block has 2^BLOCK_BITS
                n_active = _popcount((active >> at) & in_segment)
                n_updates += n_active
                core_step[segment[s, SEG_CORE], 1] += n_active
            live[b] = alive
            while fired:
                spikes[n_spikes] = block_first + _lowest_bit(fired)
                n_spikes += 1
                fired &= fired - _ONE
            if alive:
                pending[word] |= _ONE << np.uint64(j)
    return n_spikes, n_updates


@njit(cache=True, inline="always")
def _pack(u, v):
    """``u`` and ``v`` (each in int32) in one int64: ``u`` the high half, ``v mod 2^32`` the
    low; ``packed >> 32`` and ``int32(packed & (2^32 - 1))`` read them back."""
    return (np.int64(u) << 32) | (np.int64(v) & _LOW_32)


@njit(cache=True, inline="always")
def _lowest_bit(bits):
    """Index of the lowest set bit of a nonzero uint64: the count of the ones below it.
    Branch-free (a binary search's data-dependent branches cost 4% of an inference)."""
    return _popcount((bits & (~bits + _ONE)) - _ONE)


@njit(cache=True, inline="always")
def _popcount(bits):
    """The number of set bits of a uint64 (the SWAR sum, which LLVM compiles to ``popcnt``)."""
    bits = bits - ((bits >> np.uint64(1)) & np.uint64(0x5555555555555555))
    bits = (bits & np.uint64(0x3333333333333333)) + ((bits >> np.uint64(2)) & np.uint64(0x3333333333333333))
    bits = (bits + (bits >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
    return np.int64((bits * np.uint64(0x0101010101010101)) >> np.uint64(56))


@njit(cache=True)
def gather_messages(stim_source, stim_count, lo, hi, src_ptr, src_axon, src_messages, spikes,
                    n_spikes, net, message_axon, message_count, counters):
    """Messages (axon row, count) of the input arrivals ``lo:hi`` and of the ``spikes``;
    returns how many. Counts input spikes and messages (``src_messages``: a source's route
    entries, each a message on the chip however many delay rows it feeds), and each spike's
    messages and hops."""
    n = 0
    for i in range(lo, hi):
        s, k = stim_source[i], stim_count[i]
        counters[C_INPUT_SPIKES] += k
        for e in range(src_ptr[s], src_ptr[s + 1]):
            message_axon[n], message_count[n] = src_axon[e], k
            n += 1
        counters[C_INPUT_MESSAGES] += k * src_messages[s]
    out_ptr, out_axon, spike_cost = net.out_ptr, net.out_axon, net.spike_cost
    for i in range(n_spikes):
        c = spikes[i]
        for j in range(C_HOPS_NS - C_MSG_CORE + 1):
            counters[C_MSG_CORE + j] += spike_cost[c, j]
        for e in range(out_ptr[c], out_ptr[c + 1]):
            message_axon[n], message_count[n] = out_axon[e], 1
            n += 1
    return n


@njit(cache=True)
def initial_state(net):
    """Fresh compartment state ``(uv, r, q, live, hit)`` and ``pending`` bitmap: all at
    rest, the always-active compartments live and their blocks pending in slot 0. A ring
    slot holds the blocks past the last compartment that a short run may name
    (:func:`_short_run_blocks`) without setting a bit."""
    n = net.comp_neuron.size
    n_blocks = (n >> BLOCK_BITS) + 1
    ring = net.ring_slots * net.ring_stride
    live, pending = np.zeros(n_blocks, np.uint64), np.zeros(ring >> (BLOCK_BITS + 6), np.uint64)
    for c in np.flatnonzero(net.always_active):
        b = c >> BLOCK_BITS
        live[b] |= _ONE << np.uint64(c & _LAST)
        pending[b >> 6] |= _ONE << np.uint64(b & 63)
    # r is at most the largest refractory delay: it fits the type of net.refract.
    state = (np.zeros(n, np.int64), np.zeros_like(net.refract), np.zeros(ring, np.int32), live,
             np.zeros(ring >> BLOCK_BITS, np.uint64))
    return state, pending


@njit(cache=True)
def run_step(step, stim_source, stim_count, lo, hi, src_ptr, src_axon, src_messages, net, regs,
             state, pending, spikes, n_spikes, message_axon, message_count, counters, core_step):
    """Step ``step``: the arrivals ``lo:hi`` injected at the step before and the previous
    step's ``spikes[:n_spikes]`` are delivered, then the pending blocks advance (module
    docstring, steps 1-4). Returns the new spike count (``spikes[:n]`` the compartments that
    spiked). The message buffers must hold the arrivals' routes plus ``net.out_axon.size``."""
    slot = step % net.ring_slots
    n_messages = gather_messages(stim_source, stim_count, lo, hi, src_ptr, src_axon, src_messages,
                                 spikes, n_spikes, net, message_axon, message_count, counters)
    synops_before = core_step[:, 0].sum()
    deliver(n_messages, message_axon, message_count, net, state[2], state[4], pending, core_step,
            slot)
    counters[C_SYNOPS] += core_step[:, 0].sum() - synops_before
    n_spikes, n_updates = advance_blocks(net, state, regs, pending, spikes, core_step, slot)
    counters[C_UPDATES] += n_updates
    counters[C_SPIKES] += n_spikes
    counters[C_STEPS] += 1
    return n_spikes


@njit(cache=True)
def run_sample(n_steps, stim_ptr, stim_source, stim_count, src_ptr, src_axon, src_messages, net,
               regs, counters, core_work, spiked):
    """Run one sample (:func:`run_step` per step); sets ``spiked[t, net.comp_neuron[c]] = 1``
    for every spike.

    ``stim_*``: the input arrivals, CSR by step (``stim_ptr`` has ``n_steps + 1`` entries):
    source index (input neuron or address) and count. ``src_ptr``/``src_axon``: each
    source's axon rows; ``src_messages``: its route entries. ``regs``: ``(decay_bits, input_bits, current_bits)``.
    """
    state, pending = initial_state(net)
    spikes = np.empty(net.comp_neuron.size, np.int64)
    n_spikes = 0
    # A step's messages: its arrivals' routes, plus each compartment's routes at most once.
    most = 0
    for t in range(n_steps):
        routes = 0
        for i in range(stim_ptr[t], stim_ptr[t + 1]):
            routes += src_ptr[stim_source[i] + 1] - src_ptr[stim_source[i]]
        most = max(most, routes)
    message_axon = np.empty(most + net.out_axon.size, np.int64)
    message_count = np.empty(most + net.out_axon.size, np.int64)
    comp_neuron = net.comp_neuron
    for t in range(n_steps):
        lo, hi = (stim_ptr[t - 1], stim_ptr[t]) if t > 0 else (0, 0)
        n_spikes = run_step(t, stim_source, stim_count, lo, hi, src_ptr, src_axon, src_messages,
                            net, regs, state, pending, spikes, n_spikes, message_axon,
                            message_count, counters, core_work[t])
        for i in range(n_spikes):
            if comp_neuron[spikes[i]] >= 0:
                spiked[t, comp_neuron[spikes[i]]] = 1
