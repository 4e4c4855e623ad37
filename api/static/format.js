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
