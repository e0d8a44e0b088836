// The live console's sample store: every streamed channel over the last MAX_WINDOW_S of session time,
// and min/max decimation of any window to a bounded number of points per trace.

/** Longest time window the console shows [s] (10 min). */
export const MAX_WINDOW_S = 600;

/**
 * Samples of every streamed channel, oldest first, trimmed to the last `keepS` seconds.
 * Arrays grow at the end and are compacted once the trimmed head is half of them, so a push
 * is amortised O(1) and a window lookup is a binary search on time.
 */
export class LiveBuffer {
  constructor(keepS = MAX_WINDOW_S) {
    this.keepS = keepS;
    this.clear();
  }

  clear() {
    this.t = [];
    this.cols = new Map();
    this.head = 0; // index of the oldest kept sample
    this.base = 0; // samples compacted away so far: head + base numbers a sample for good
  }

  get length() {
    return this.t.length - this.head;
  }
  get lastT() {
    return this.length ? this.t[this.t.length - 1] : null;
  }
  names() {
    return [...this.cols.keys()];
  }

  /** The newest value of a channel (null if it never arrived or was null). */
  last(name) {
    const c = this.cols.get(name);
    return c && c.length > this.head ? c[c.length - 1] : null;
  }

  /** Append a block: `t` ascending sample times [s], `channels` name -> values (same length as t). */
  push(t, channels) {
    const n = t.length;
    if (!n) return;
    const fill = this.t.length;
    for (const [name, v] of Object.entries(channels)) {
      if (!Array.isArray(v) || v.length !== n) continue;
      let c = this.cols.get(name);
      if (!c) {
        c = new Array(fill).fill(null);
        this.cols.set(name, c);
      }
      for (let k = 0; k < n; k++) c.push(v[k]);
    }
    for (const [name, c] of this.cols) if (!(name in channels) || c.length !== fill + n) while (c.length < fill + n) c.push(null);
    for (let k = 0; k < n; k++) this.t.push(t[k]);
    const cutoff = t[n - 1] - this.keepS;
    while (this.head < this.t.length && this.t[this.head] < cutoff) this.head += 1;
    if (this.head > 4096 && this.head > this.t.length / 2) {
      this.t = this.t.slice(this.head);
      for (const [name, c] of this.cols) this.cols.set(name, c.slice(this.head));
      this.base += this.head;
      this.head = 0;
    }
  }

  /** First kept index with t >= t0. */
  _lower(t0) {
    let lo = this.head,
      hi = this.t.length;
    while (lo < hi) {
      const mid = (lo + hi) >>> 1;
      if (this.t[mid] < t0) lo = mid + 1;
      else hi = mid;
    }
    return lo;
  }

  /**
   * The samples of `names` in [t0, t1], min/max-decimated to at most `maxPoints` points per trace.
   *
   * Buckets are aligned to absolute sample numbers, so a sliding window keeps its buckets (the
   * trace does not shimmer as it scrolls); each bucket gives its minimum and maximum in time order,
   * so peaks survive.  A bucket with no finite value gives a null (a gap in the line).
   * Returns {x, ys: [array per name], n: samples in the window, decimated}.
   */
  window(names, t0, t1, maxPoints) {
    const i0 = this._lower(t0),
      i1 = Math.max(i0, this._lower(t1 + 1e-12));
    const n = i1 - i0;
    const cols = names.map((name) => this.cols.get(name));
    if (n <= maxPoints) {
      return {
        x: this.t.slice(i0, i1),
        ys: cols.map((c) => (c ? c.slice(i0, i1) : new Array(n).fill(null))),
        n,
        decimated: false,
      };
    }
    const size = Math.ceil(n / Math.max(1, Math.floor(maxPoints / 2)));
    const x = [],
      ys = cols.map(() => []);
    const first = Math.floor((i0 + this.base) / size) * size - this.base;
    for (let b = first; b < i1; b += size) {
      const lo = Math.max(b, i0),
        hi = Math.min(b + size, i1);
      // one x pair per bucket: where the first trace's extrema are (all traces share the x)
      let kMin = -1,
        kMax = -1;
      const ref = cols[0];
      if (ref) {
        let vMin = Infinity,
          vMax = -Infinity;
        for (let k = lo; k < hi; k++) {
          const v = ref[k];
          if (v !== null && v < vMin) {
            vMin = v;
            kMin = k;
          }
          if (v !== null && v > vMax) {
            vMax = v;
            kMax = k;
          }
        }
      }
      if (kMin < 0) {
        kMin = lo;
        kMax = hi - 1;
      }
      const [ka, kb] = kMin <= kMax ? [kMin, kMax] : [kMax, kMin];
      x.push(this.t[ka], this.t[kb]);
      cols.forEach((c, j) => {
        if (!c) {
          ys[j].push(null, null);
          return;
        }
        let mn = Infinity,
          mx = -Infinity;
        for (let k = lo; k < hi; k++) {
          const v = c[k];
          if (v !== null && Number.isFinite(v)) {
            if (v < mn) mn = v;
            if (v > mx) mx = v;
          }
        }
        if (mn > mx) {
          ys[j].push(null, null);
          return;
        }
        // the first trace follows its extrema exactly; the others give their min/max in the same order
        const rising = j === 0 ? kMin <= kMax : c[ka] === null || c[kb] === null || c[ka] <= c[kb];
        ys[j].push(rising ? mn : mx, rising ? mx : mn);
      });
    }
    return { x, ys, n, decimated: true };
  }
}
