//! How a track's keys are picked (see the parent module's docs, step 3): a track as a
//! [`Curve`], and the fits that key it: greedy ([`greedy_replay`], replaying an earlier round's
//! steps where nothing they read changed), looking ahead ([`look_ahead`]), and by a search over
//! frames ([`search_frames`]).

use glam::DVec3;

/// One track as a curve the greedy fitter can key.
pub(super) trait Curve: Sync {
    type K: Copy + Send;
    fn pin(&self, i: usize, near: Option<&Self::K>) -> Self::K;
    fn tangent(&self, base: &Self::K, i: usize) -> DVec3;
    /// [`Curve::tangent`] for estimates only (a rotation's logarithm by the first two terms of
    /// its series where the angle is small).
    fn tangent_estimate(&self, base: &Self::K, i: usize) -> DVec3 {
        self.tangent(base, i)
    }
    /// [`Curve::tangent`] (or [`Curve::tangent_estimate`] unless `exact`) at each frame of
    /// `frames`, appended to `out`.
    fn tangents(
        &self,
        base: &Self::K,
        frames: std::ops::Range<usize>,
        exact: bool,
        out: &mut Vec<DVec3>,
    ) {
        out.extend(frames.map(|i| {
            if exact {
                self.tangent(base, i)
            } else {
                self.tangent_estimate(base, i)
            }
        }));
    }
    fn retract(&self, base: &Self::K, y: DVec3) -> Self::K;
    /// [`Curve::retract`], or `None` when that key, played as itself at frame `end` (a segment's
    /// far end), surely puts a point over its allowance there: told without making the key.
    fn retract_unless_over(
        &self,
        base: &Self::K,
        y: DVec3,
        _end: Option<usize>,
    ) -> Option<Self::K> {
        Some(self.retract(base, y))
    }
    /// A segment from key `a` to key `b`, prepared for [`Curve::err_at`] at many frames.
    type Seg;
    fn segment(&self, a: &Self::K, b: &Self::K) -> Self::Seg;
    /// [`Curve::segment`] for estimates only: may play a little differently (a rotation's slerp
    /// as its normalized lerp, the same to the cube of the angle on a fit's short segments).
    fn segment_estimate(&self, a: &Self::K, b: &Self::K) -> Self::Seg {
        self.segment(a, b)
    }
    /// Excess of the error at frame `i` over its allowance, played at factor `u` of `seg`.
    fn err_at(&self, seg: &Self::Seg, u: f64, i: usize) -> f64;
    /// Whether [`Curve::err_at`] is `<= 0` (told without the excess where that is quicker).
    fn ok_at(&self, seg: &Self::Seg, u: f64, i: usize) -> bool {
        self.err_at(seg, u, i) <= 0.0
    }
    /// Whether two keys are the same bit for bit.
    fn same(a: &Self::K, b: &Self::K) -> bool;
    /// A step in tangent space about the size of the allowance at frame `i`.
    fn scale(&self, i: usize) -> f64;
    /// [`Curve::retract`] for estimates only, never stored: a rotation without the int16
    /// rounding (a translation's float32 rounding is kept, it costs nothing).
    fn retract_estimate(&self, base: &Self::K, y: DVec3) -> Self::K {
        self.retract(base, y)
    }
}

/// A track's frame times: where a key at each frame is stored (`key`: on a time grid when the
/// file stores its times on one, else the frame's own time) and where the error is measured
/// (`at`, the frames' own times). A frame's key is stored at or after the frame and before the
/// next one, so frame `i` plays between the keys around it at `(at[i] - key[a]) / (key[b] -
/// key[a])`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Times<'a> {
    pub(super) key: &'a [f32],
    pub(super) at: &'a [f32],
}

impl<'a> Times<'a> {
    /// Keys stored at the frames' own times.
    #[cfg(test)]
    pub(super) fn own(t: &'a [f32]) -> Times<'a> {
        Times { key: t, at: t }
    }

    /// The number of frames.
    pub(super) fn len(&self) -> usize {
        self.at.len()
    }
}

/// How a fit picks a track's keys.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Keying {
    /// Each segment reaches as far as it can ([`greedy`]).
    Greedy,
    /// Each key is picked by how far the next segment then reaches ([`look_ahead`]).
    LookAhead,
    /// A search over frames, each frame extending one of the partial key sets ending there
    /// ([`search_frames`]), as wide as the [`Width`] says.
    Frames(Width),
}

/// Keys one track as `keying` says: a greedy fit replays an earlier run's steps where it can
/// (see [`greedy_replay`]); the search over frames starts afresh and leaves no steps.
pub(super) fn key_track<C: Curve>(
    c: &C,
    times: Times<'_>,
    (forced, keying): (&[bool], Keying),
    replay: Option<Replay<'_, C::K>>,
    steps: &mut Vec<Step<C::K>>,
) -> (Vec<usize>, Vec<C::K>) {
    match keying {
        Keying::Frames(width) => {
            steps.clear();
            search_frames(c, times, forced, width)
        }
        Keying::Greedy => greedy_replay(c, times, (forced, false), replay, steps),
        Keying::LookAhead => greedy_replay(c, times, (forced, true), replay, steps),
    }
}

/// The first forced frame after each frame (the last frame when none): a segment ends there.
fn next_forced_frames(forced: &[bool]) -> Vec<usize> {
    let f = forced.len();
    let mut next = vec![f.saturating_sub(1); f];
    for i in (0..f.saturating_sub(1)).rev() {
        next[i] = if forced[i + 1] { i + 1 } else { next[i + 1] };
    }
    next
}

/// Greedy forward keying with free key values (see the module docs). Returns key frames and values.
pub(super) fn greedy<C: Curve>(
    c: &C,
    times: Times<'_>,
    forced: &[bool],
) -> (Vec<usize>, Vec<C::K>) {
    greedy_replay(c, times, (forced, false), None, &mut Vec::new())
}

/// One step of [`greedy`] as taken: from the key at frame `a` (value `va`, after a segment of
/// `len` frames) to the key at frame `b` (value `vb`), having read the curve at frames up to
/// `reach` (and none at or before `a`).
#[derive(Clone, Copy, Debug)]
pub(super) struct Step<K> {
    a: usize,
    va: K,
    len: usize,
    b: usize,
    vb: K,
    reach: usize,
}

/// The steps of an earlier [`greedy`] run on the same times and forced frames, and per frame
/// the count of frames before it whose curve values changed since (`dirty[i]`, `f + 1` long).
pub(super) struct Replay<'a, K> {
    pub(super) steps: &'a [Step<K>],
    pub(super) dirty: &'a [usize],
}

/// `dirty` counts of [`Replay`] over `f` frames, `same(i)` telling whether frame `i`'s curve
/// values are those an earlier run read.
pub(super) fn dirty_counts(f: usize, same: impl Fn(usize) -> bool) -> Vec<usize> {
    let mut d = Vec::with_capacity(f + 1);
    d.push(0);
    for i in 0..f {
        let x = d[i] + usize::from(!same(i));
        d.push(x);
    }
    d
}

/// [`greedy`], taking a step of an earlier run as it was wherever it starts from the same key
/// after the same segment length and every frame it read is unchanged (the step is a function
/// of exactly those); records its steps in `steps`.
pub(super) fn greedy_replay<C: Curve>(
    c: &C,
    times: Times<'_>,
    (forced, lookahead): (&[bool], bool),
    replay: Option<Replay<'_, C::K>>,
    steps: &mut Vec<Step<C::K>>,
) -> (Vec<usize>, Vec<C::K>) {
    let f = times.len();
    steps.clear();
    // room for a key at every frame up front: growing these one key at a time reallocated
    // (and the kernel zeroed fresh pages for) most of the fit's memory traffic
    steps.reserve(f);
    let mut frames = Vec::with_capacity(f);
    frames.push(0);
    let mut keys = Vec::with_capacity(f);
    keys.push(c.pin(0, None));
    let mut a = 0;
    let mut tang: Vec<DVec3> = Vec::new();
    let mut tang2: Vec<DVec3> = Vec::new();
    let mut last_len = 1;
    let mut next_old = 0;
    let next_forced = next_forced_frames(forced);
    while a + 1 < f {
        let va = keys[keys.len() - 1];
        if let Some(r) = &replay {
            while next_old < r.steps.len() && r.steps[next_old].a < a {
                next_old += 1;
            }
            if let Some(s) = r.steps.get(next_old) {
                if s.a == a
                    && s.len == last_len
                    && C::same(&s.va, &va)
                    && r.dirty[s.reach + 1] == r.dirty[a + 1]
                {
                    steps.push(*s);
                    last_len = s.b - a;
                    frames.push(s.b);
                    keys.push(s.vb);
                    a = s.b;
                    continue;
                }
            }
        }
        let lim = next_forced[a];
        // (the frames read: the tangents this step's search filled)
        let (mut good, mut read) = if lookahead {
            let g = longest(c, times, (a, &va), (a + 1, lim), last_len, &mut tang, true);
            (g, a + tang.len())
        } else {
            let g = longest_confirmed(
                c,
                times,
                (a, &va),
                (a + 1, lim),
                last_len,
                (&mut tang, &mut tang2),
            );
            (g, a + tang.len().max(tang2.len()))
        };
        if lookahead {
            if let Some(g) = good {
                let (better, r) =
                    look_ahead(c, times, &next_forced, (a, &va), g, &mut tang, &mut tang2);
                good = Some(better);
                read = read.max(r);
            }
        }
        // nothing passes (the target itself is out of reach): key the next frame; the full
        // check finds the point and tightens the fits above it
        let (b, vb) = good.unwrap_or_else(|| (a + 1, key_next_frame(c, times, (a, &va))));
        steps.push(Step {
            a,
            va,
            len: last_len,
            b,
            vb,
            reach: read,
        });
        last_len = b - a;
        frames.push(b);
        keys.push(vb);
        a = b;
    }
    (frames, keys)
}

/// The key at frame `a + 1` after the key `(a, va)` that plays that frame's target: the target
/// itself where the key sits at the frame, else the target carried on to where the key is stored
/// (the least-squares value of the one-frame segment), rounded for storage.
fn key_next_frame<C: Curve>(c: &C, times: Times<'_>, (a, va): (usize, &C::K)) -> C::K {
    let b = a + 1;
    if times.key[b] == times.at[b] {
        return c.pin(b, Some(va));
    }
    let ta = times.key[a] as f64;
    let u = (times.at[b] as f64 - ta) / (times.key[b] as f64 - ta);
    c.retract(va, c.tangent(va, b) / u)
}

/// The least-squares end value of a segment from `(a, va)` to `b` (tangents at `va` cached in
/// `tang`), rounded for storage when `exact` (an estimate otherwise), or `None` when some frame
/// of the segment is over.
fn fit_end<C: Curve>(
    c: &C,
    times: Times<'_>,
    (a, va): (usize, &C::K),
    b: usize,
    tang: &mut Vec<DVec3>,
    exact: bool,
) -> Option<C::K> {
    if tang.len() < b - a {
        c.tangents(va, a + 1 + tang.len()..b + 1, exact, tang);
    }
    let ta = times.key[a] as f64;
    let span = times.key[b] as f64 - ta;
    let (mut num, mut den) = (DVec3::ZERO, 0.0);
    for i in a + 1..=b {
        let u = (times.at[i] as f64 - ta) / span;
        num += tang[i - a - 1] * u;
        den += u * u;
    }
    // where frame `b` plays the key itself
    let end = (span > 0.0 && times.key[b] == times.at[b]).then_some(b);
    let vb = if exact {
        c.retract_unless_over(va, num / den, end)?
    } else {
        c.retract_estimate(va, num / den)
    };
    segment_ok(c, times, (a, va), (b, &vb), exact).then_some(vb)
}

/// Whether every frame of the segment `(a, va)` to `(b, vb)` is within its allowance (estimated
/// unless `exact`, see [`Curve::segment_estimate`]).
pub(super) fn segment_ok<C: Curve>(
    c: &C,
    times: Times<'_>,
    (a, va): (usize, &C::K),
    (b, vb): (usize, &C::K),
    exact: bool,
) -> bool {
    let ta = times.key[a] as f64;
    let span = times.key[b] as f64 - ta;
    let seg = if exact {
        c.segment(va, vb)
    } else {
        c.segment_estimate(va, vb)
    };
    // a key is stored at or after its frame and before the next: frames a+1..=b play here
    (a + 1..=b).rev().all(|i| {
        let u = (times.at[i] as f64 - ta) / span;
        c.ok_at(&seg, u, i)
    })
}

/// How far [`look_ahead`] moves a key's value from the least-squares one, in units of
/// [`Curve::scale`] (0.25, 0.4, 0.6 and 0.8 measured too: 0.5 left the fewest bytes).
const LOOK_STEP: f64 = 0.5;

/// How many frames before the farthest one [`look_ahead`] also tries to end a segment at (1 and
/// 3 measured too).
const LOOK_BACK: usize = 2;

/// The `k`-th of the seven values the look-ahead and the search try at an end, as a move in
/// tangent space: none, then `step` along each axis, plus and minus.
fn value_move(k: usize, step: f64) -> DVec3 {
    let mut y = DVec3::ZERO;
    if k > 0 {
        y[(k - 1) / 2] = if k % 2 == 1 { step } else { -step };
    }
    y
}

/// The end of the segment from `(a, va)` that lets the next segment reach farthest: besides the
/// farthest end `good` (frame and least-squares value), the ends up to [`LOOK_BACK`] frames
/// before it, each with its least-squares value and that value moved by [`LOOK_STEP`] along
/// each tangent axis both ways. An end is tried when its own segment passes the estimate
/// ([`Curve::segment_estimate`], values not rounded for storage) and scored by the search its next
/// step would run, estimated the same way; the end picked is rounded and its segment checked
/// exactly, else `good` stays. Returns the end and the last frame read.
fn look_ahead<C: Curve>(
    c: &C,
    times: Times<'_>,
    next_forced: &[usize],
    (a, va): (usize, &C::K),
    good: (usize, C::K),
    tang: &mut Vec<DVec3>,
    tang2: &mut Vec<DVec3>,
) -> ((usize, C::K), usize) {
    let (gb, gv) = good;
    let mut read = a + tang.len();
    if gb + 1 >= times.len() {
        return (good, read);
    }
    let mut best = longest(
        c,
        times,
        (gb, &gv),
        (gb + 1, next_forced[gb]),
        gb - a,
        tang2,
        false,
    )
    .map_or(gb, |x| x.0);
    read = read.max(gb + tang2.len());
    let mut pick: Option<(usize, C::K, DVec3)> = None;
    let first = gb.saturating_sub(LOOK_BACK).max(a + 1);
    for (b, &lim_b) in next_forced.iter().enumerate().take(gb + 1).skip(first) {
        let base = if b == gb {
            gv
        } else {
            match fit_end(c, times, (a, va), b, tang, false) {
                Some(v) => v,
                None => continue,
            }
        };
        let step = LOOK_STEP * c.scale(b);
        for k in 0..7 {
            if k == 0 && b == gb {
                continue; // `good` itself
            }
            let y = value_move(k, step);
            // only an end whose next segment reaches past the best so far counts
            let t = best + 1;
            if t > lim_b {
                continue;
            }
            let est = c.retract_estimate(&base, y);
            if !segment_ok(c, times, (a, va), (b, &est), false) {
                continue;
            }
            // (scored by the search the next step runs, from this segment's length)
            let reached =
                longest(c, times, (b, &est), (t, lim_b), b - a, tang2, false).map(|x| x.0);
            read = read.max(b + tang2.len());
            if let Some(r) = reached {
                best = r;
                pick = Some((b, base, y));
            }
        }
    }
    if let Some((b, base, y)) = pick {
        let vb = c.retract(&base, y);
        if segment_ok(c, times, (a, va), (b, &vb), true) {
            return ((b, vb), read);
        }
    }
    (good, read)
}

/// How widely [`search_frames`] searches (docs/BENCHMARKS.md, tenth, fourteenth and fifteenth
/// passes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Width {
    /// How many of the partial key sets ending at a frame are scored (two at least: the spread
    /// picks that many evenly spaced candidates).
    spread: usize,
    /// How many frames before its farthest end a segment is also ended at.
    back: usize,
    /// How many values each end is tried with: its least-squares one, then that value moved by
    /// [`FRAME_STEP`] along each tangent axis both ways (1, 3, 5 or 7).
    values: usize,
}

const _: () = assert!(Width::WIDE.holds() && Width::NARROW.holds());

impl Width {
    /// Whether the search can run this wide: the spread picks `spread` evenly spaced
    /// candidates (two at least); the least-squares value is always tried, so every extended set
    /// leaves a checked one, and `value_move` moves along three axes both ways.
    const fn holds(self) -> bool {
        self.spread >= 2 && self.values % 2 == 1 && self.values <= 7
    }

    /// `--effort best`: 24 sets scored (1 to all measured in the tenth pass; 12 until the
    /// scoring searches started at the reach to beat, which made 24 cost what 12 had: 16 and 32
    /// measured then too, fourteenth pass), ends up to four frames back (3 until the fourteenth
    /// pass: 4 left 0.2-0.5 % fewer bytes, 5 fewer than 3 but more than 4), every moved value.
    pub(super) const WIDE: Width = Width {
        spread: 24,
        back: 4,
        values: 7,
    };
    /// `--effort balanced`: two sets scored, the farthest end and the frame before it, the
    /// least-squares values only (on CMU 01_03 the fit takes a fifth of the wide search's
    /// time for 3 % more bytes; fifteenth pass).
    pub(super) const NARROW: Width = Width {
        spread: 2,
        back: 1,
        values: 1,
    };
}

/// How far [`search_frames`] moves a key's value from the least-squares one, in units of
/// [`Curve::scale`].
const FRAME_STEP: f64 = 0.35;

/// A partial key set of [`search_frames`]: its key count, its last key's value, the length of
/// its last segment, and the frame and index of the partial set it extends.
#[derive(Clone, Copy)]
struct Partial<K> {
    count: u32,
    val: K,
    len: usize,
    from: (usize, usize),
    /// Whether its last segment needs no check when scored: a least-squares end that passed, or
    /// the next frame pinned where nothing passed (a moved value is checked once scored).
    checked: bool,
}

/// Whether the partial key set `x` ending at frame `b` of [`search_frames`] has a last segment
/// that passes (on estimates).
fn partial_passes<C: Curve>(
    c: &C,
    times: Times<'_>,
    states: &[Vec<Partial<C::K>>],
    b: usize,
    x: usize,
) -> bool {
    let s = &states[b][x];
    let (pa, px) = s.from;
    s.checked || segment_ok(c, times, (pa, &states[pa][px].val), (b, &s.val), false)
}

/// The partial key set of [`search_frames`] kept at a frame: how far its next segment reaches,
/// its index, and that segment's end (frame and least-squares value), if any passes.
struct Scored<K> {
    reach: usize,
    x: usize,
    end: Option<(usize, K)>,
}

/// Keys by a search over frames (the fit of [`Keying::Frames`]). Each frame holds the partial
/// key sets that end there and extends one of them: of those with the fewest keys, the one from
/// whose last key the next segment reaches farthest (up to `width.spread` of them scored by
/// the search [`longest`] runs, on estimates: [`Curve::segment_estimate`], values not rounded
/// for storage). It is extended to the ends up to `width.back` frames before its farthest one,
/// each with its least-squares value and (`width.values` of them in all) that value moved by
/// [`FRAME_STEP`] along the tangent axes both ways (a moved value's segment is checked once its
/// set is scored). The set chosen at
/// the last frame is rounded for storage and each segment checked exactly; a segment that fails
/// is keyed greedily up to its end.
pub(super) fn search_frames<C: Curve>(
    c: &C,
    times: Times<'_>,
    forced: &[bool],
    width: Width,
) -> (Vec<usize>, Vec<C::K>) {
    let f = times.len();
    let next_forced = next_forced_frames(forced);
    let mut states: Vec<Vec<Partial<C::K>>> = (0..f).map(|_| Vec::new()).collect();
    states[0].push(Partial {
        count: 1,
        val: c.pin(0, None),
        len: 1,
        from: (usize::MAX, 0),
        checked: true,
    });
    let (mut tang, mut tang_best) = (Vec::new(), Vec::new());
    for a in 0..f.saturating_sub(1) {
        let here = &states[a];
        // a moved value's segment is checked only once its set is scored
        let passes = |x: usize| partial_passes(c, times, &states, a, x);
        let mut order: Vec<usize> = (0..here.len()).collect();
        order.sort_by_key(|&x| here[x].count);
        let lim = next_forced[a];
        // of the passing sets with the fewest keys, the first scored that reaches farthest,
        // its reach and its tangents
        let mut best: Option<Scored<C::K>> = None;
        let mut g0 = 0;
        while g0 < order.len() && best.is_none() {
            let m = here[order[g0]].count;
            let n = order[g0..]
                .iter()
                .take_while(|&&x| here[x].count == m)
                .count();
            let group = &order[g0..g0 + n];
            g0 += n;
            let spread: Vec<usize> = if n <= width.spread {
                group.to_vec()
            } else {
                (0..width.spread)
                    .map(|y| group[y * (n - 1) / (width.spread - 1)])
                    .collect()
            };
            // the spread first; when none of it passes, the first of the rest that does
            let rest = group.iter().copied().filter(|x| !spread.contains(x));
            for (x, from_spread) in spread
                .iter()
                .map(|&x| (x, true))
                .chain(rest.map(|x| (x, false)))
            {
                if !from_spread && best.is_some() {
                    break;
                }
                // (a set that cannot beat the best so far is told early)
                let need = best.as_ref().map_or(a + 1, |b| b.reach + 1);
                if need > lim && best.is_some() {
                    break;
                }
                if !passes(x) {
                    continue;
                }
                let s = here[x];
                let r = longest(c, times, (a, &s.val), (need, lim), s.len, &mut tang, false);
                if best.is_none() || r.is_some() {
                    best = Some(Scored {
                        reach: r.map_or(a, |r| r.0),
                        x,
                        end: r,
                    });
                    std::mem::swap(&mut tang, &mut tang_best);
                }
            }
        }
        let Some(Scored { x, end, .. }) = best else {
            // nothing extends a set ending here, so nothing reads them again
            states[a] = Vec::new();
            continue;
        };
        // only the set extended is read again (by the sets it starts and the trace back), so it
        // is kept alone at index 0: the others' memory goes back to the allocator for the
        // frames ahead
        let s = states[a][x];
        states[a] = vec![s];
        let x = 0;
        let Some((gb, gv)) = end else {
            // nothing passes from it: key the next frame (the exact pass tells the rest)
            states[a + 1].push(Partial {
                count: s.count + 1,
                val: key_next_frame(c, times, (a, &s.val)),
                len: 1,
                from: (a, x),
                checked: true,
            });
            continue;
        };
        let first = gb.saturating_sub(width.back).max(a + 1);
        for (b, at_b) in states.iter_mut().enumerate().take(gb + 1).skip(first) {
            let base = if b == gb {
                gv
            } else {
                match fit_end(c, times, (a, &s.val), b, &mut tang_best, false) {
                    Some(v) => v,
                    None => continue,
                }
            };
            let step = FRAME_STEP * c.scale(b);
            for k in 0..width.values {
                let y = value_move(k, step);
                let est = if k == 0 {
                    base
                } else {
                    c.retract_estimate(&base, y)
                };
                at_b.push(Partial {
                    count: s.count + 1,
                    val: est,
                    len: b - a,
                    from: (a, x),
                    checked: k == 0,
                });
            }
        }
    }
    // the fewest keys at the last frame (of the sets whose last segment passes), traced back;
    // there is always one (every extended set leaves a checked one at each end it reaches)
    let last = &states[f - 1];
    let fewest = (0..last.len())
        .filter(|&x| partial_passes(c, times, &states, f - 1, x))
        .min_by_key(|&x| last[x].count);
    let Some(mut x) = fewest else {
        return greedy(c, times, forced);
    };
    let mut at = f - 1;
    let mut path = Vec::new();
    loop {
        let s = states[at][x];
        path.push((at, s.val));
        if s.from.0 == usize::MAX {
            break;
        }
        (at, x) = s.from;
    }
    path.reverse();
    // the keys rounded for storage, each segment checked exactly
    let mut frames = vec![0];
    let mut keys = vec![path[0].1];
    let (mut p, mut last_len) = (1, 1);
    while p < path.len() {
        let (a, va) = (frames[frames.len() - 1], keys[keys.len() - 1]);
        let (b, est) = path[p];
        let vb = c.retract(&est, DVec3::ZERO);
        let (nb, nv) = if segment_ok(c, times, (a, &va), (b, &vb), true) {
            (b, vb)
        } else {
            longest(c, times, (a, &va), (a + 1, b), last_len, &mut tang, true)
                .unwrap_or_else(|| (a + 1, key_next_frame(c, times, (a, &va))))
        };
        frames.push(nb);
        keys.push(nv);
        last_len = nb - a;
        if nb == b {
            p += 1;
        }
    }
    (frames, keys)
}

/// [`longest`] searched on estimates, its end then keyed exactly: the farthest end the estimates
/// reach, else the frame before it, else the exact search below it (`tang` the exact tangents
/// read, `tang_est` the estimated ones).
fn longest_confirmed<C: Curve>(
    c: &C,
    times: Times<'_>,
    (a, va): (usize, &C::K),
    (need, lim): (usize, usize),
    last_len: usize,
    (tang, tang_est): (&mut Vec<DVec3>, &mut Vec<DVec3>),
) -> Option<(usize, C::K)> {
    let est = longest(c, times, (a, va), (need, lim), last_len, tang_est, false);
    tang.clear();
    let top = match est {
        Some((b, _)) => {
            for e in [b, b - 1] {
                if e < need || e <= a {
                    break;
                }
                if let Some(v) = fit_end(c, times, (a, va), e, tang, true) {
                    return Some((e, v));
                }
            }
            b.saturating_sub(2)
        }
        None => lim,
    };
    // (an end at or before `a` is no segment)
    if top < need.max(a + 1) {
        return None;
    }
    longest(c, times, (a, va), (need, top), last_len, tang, true)
}

/// The farthest frame up to `lim` a segment from `(a, va)` reaches with a least-squares end
/// value, searched from `last_len` (or from `need` when that is farther: a scoring search has a
/// reach to beat), or `None` when it is before `need` (told as soon as the search knows); `tang`
/// holds the tangents read (cleared first).
fn longest<C: Curve>(
    c: &C,
    times: Times<'_>,
    (a, va): (usize, &C::K),
    (need, lim): (usize, usize),
    last_len: usize,
    tang: &mut Vec<DVec3>,
    exact: bool,
) -> Option<(usize, C::K)> {
    tang.clear();
    let mut good: Option<(usize, C::K)> = None;
    let mut bad: Option<usize> = None;
    let mut step = last_len.max(1).max(need.saturating_sub(a));
    if step > 1 {
        if let Some(v) = fit_end(c, times, (a, va), (a + step).min(lim), tang, exact) {
            good = Some(((a + step).min(lim), v));
            step *= 2;
        } else {
            bad = Some((a + step).min(lim));
            if bad <= Some(need) {
                return None;
            }
            if let Some(v) = fit_end(c, times, (a, va), a + 1, tang, exact) {
                good = Some((a + 1, v));
            }
        }
    }
    while bad.is_none() && good.is_none_or(|(g, _)| g < lim) {
        let b = (a + step).min(lim);
        match fit_end(c, times, (a, va), b, tang, exact) {
            Some(v) => {
                good = Some((b, v));
                step *= 2;
            }
            None if b <= need => return None,
            None => bad = Some(b),
        }
    }
    if let (Some((mut lo, mut lv)), Some(mut hi)) = (good, bad) {
        while hi - lo > 1 {
            let mid = lo + (hi - lo) / 2;
            match fit_end(c, times, (a, va), mid, tang, exact) {
                Some(v) => {
                    lo = mid;
                    lv = v;
                }
                None if mid <= need => return None,
                None => hi = mid,
            }
        }
        good = Some((lo, lv));
    }
    good.filter(|g| g.0 >= need)
}
