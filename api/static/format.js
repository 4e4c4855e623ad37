// Numbers as the page shows them: `digits` significant digits, trailing zeros of the
// mantissa dropped (never the exponent's: 3.411e-20 stays 3.411e-20), missing as "–".
export function fmt(x, digits = 4) {
  if (x === null || x === undefined) return "–";
  if (typeof x === "boolean") return x ? "yes" : "no";
  if (!Number.isFinite(x)) return String(x);
  const [mantissa, exponent] = Number(x).toPrecision(digits).split("e");
  const trimmed = mantissa.includes(".") ? mantissa.replace(/0+$/, "").replace(/\.$/, "") : mantissa;
  return exponent === undefined ? trimmed : `${trimmed}e${exponent}`;
}

// round ticks: the largest step of 1, 2 or 5 times a power of ten that gives at least
// four ticks inside [lo, hi] (a step just above a fifth of the range would give two)
export function ticks(lo, hi, n = 4) {
  if (!(hi > lo)) return [lo];
  const p = 10 ** Math.floor(Math.log10((hi - lo) / n));
  const steps = [10, 5, 2, 1, 0.5, 0.2, 0.1].map((f) => f * p);
  const count = (st) => Math.floor(hi / st + 1e-9) - Math.ceil(lo / st - 1e-9) + 1;
  const step = steps.find((st) => count(st) >= n) ?? steps[steps.length - 1];
  const out = [];
  // k times the step, never a running sum (its rounding would show in the labels)
  for (let k = Math.ceil(lo / step - 1e-9); k * step <= hi + step * 1e-9; k++) out.push(k === 0 ? 0 : k * step);
  return out;
}

// what the stable points' CSV link holds: every row, or the first `cap` of `n`
export function capText(pt, n, cap) {
  const num = (v) => v.toLocaleString("en-US");
  return n > cap
    ? `(${pt} poles: the first ${num(cap)} of ${num(n)} rows; page through /v1/jobs/{id}/points with offset for the rest)`
    : `(${pt} poles: all ${num(n)} rows)`;
}

// a tick's label: as many significant digits as its step needs (a step is 1, 2 or 5 times a
// power of ten: 101.5 is not "102"), at least three
export function tickLabel(v, step) {
  if (v === 0) return "0";
  const digits = Math.floor(Math.log10(Math.abs(v))) - Math.floor(Math.log10(step)) + 1;
  return fmt(v, Math.min(17, Math.max(3, digits)));
}
