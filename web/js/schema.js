// Form fields from the server's published run schemas (OpenAPI components): bounds, defaults,
// units and help come from engine_core.config through /openapi.json, never retyped here.
// A spec keeps what only the page knows: its label, when it shows, cross-field checks, a
// `preset` starting value where the page starts elsewhere than the schema default, and a
// `limit` naming a server setting (GET /api/meta limits) that narrows the schema's maximum.
// The sequence editor's cells take theirs from the step schemas through `fieldBounds`.
import { api } from "./api.js";

let schemasPromise = null;

/** The component schemas of /openapi.json (cached). */
export function runSchemas() {
  return (schemasPromise ??= fetch("/openapi.json")
    .then((r) => r.json())
    .then((s) => s.components.schemas)
    .catch((e) => {
      schemasPromise = null;
      throw e;
    }));
}

const deref = (node, defs) => {
  while (node && node.$ref) node = defs[node.$ref.split("/").pop()];
  return node;
};

/** The non-null branch of an optional field (`anyOf: [X, {type: "null"}]`). */
function nonNull(node, defs) {
  node = deref(node, defs);
  const alts = node && (node.anyOf || node.oneOf);
  if (!alts || node.discriminator) return node;
  const real = alts.map((a) => deref(a, defs)).filter((a) => a && a.type !== "null");
  return real.length === 1 ? real[0] : node;
}

/** The variants of a discriminated union (or the one model). */
function variants(node, defs) {
  node = nonNull(node, defs);
  const alts = node && (node.oneOf || node.anyOf);
  return alts ? alts.map((a) => deref(a, defs)) : [node];
}

/** The schema of run kind `kind` at dotted `path` (a union's variant picked by `variant`, else the first holding the next key). */
export function schemaAt(defs, kind, path, variant) {
  const mapping = defs.RunConfig?.discriminator?.mapping || {};
  let prop = { $ref: mapping[kind] };
  for (const key of path.split(".")) {
    const options = variants(prop, defs).filter((v) => v && v.properties && key in v.properties);
    const chosen = options.find((v) => variant && v.properties.type?.const === variant) || options[0];
    if (!chosen) return null;
    prop = chosen.properties[key];
  }
  return prop;
}

/** A number schema's `min`/`max`, each with whether it is exclusive (only those the schema states). */
function numberBounds(leaf) {
  const out = {};
  if (leaf.exclusiveMinimum !== undefined) Object.assign(out, { min: leaf.exclusiveMinimum, minExclusive: true });
  else if (leaf.minimum !== undefined) Object.assign(out, { min: leaf.minimum, minExclusive: false });
  if (leaf.exclusiveMaximum !== undefined) Object.assign(out, { max: leaf.exclusiveMaximum, maxExclusive: true });
  else if (leaf.maximum !== undefined) Object.assign(out, { max: leaf.maximum, maxExclusive: false });
  return out;
}

const allowsNull = (node, defs) =>
  (deref(node, defs)?.anyOf || deref(node, defs)?.oneOf || []).some((a) => deref(a, defs)?.type === "null");

/**
 * The bounds of the field at dotted `path` of the component schema `component` (e.g. "SequenceStep",
 * "settle.band_rpm"): `min`/`max` with their exclusivity, `enum`, and `optional` (null is allowed on
 * the way to it and no level requires it: an empty cell is left out). `null` if there is no such field.
 */
export function fieldBounds(defs, component, path) {
  let model = deref(defs[component], defs);
  let optional = false;
  let leaf = null;
  for (const key of path.split(".")) {
    const prop = model?.properties?.[key];
    if (!prop) return null;
    optional ||= allowsNull(prop, defs) && !(model.required || []).includes(key);
    leaf = nonNull(prop, defs) || {};
    model = leaf;
  }
  return { optional, ...numberBounds(leaf), ...(leaf.enum ? { enum: leaf.enum } : {}) };
}

const UNITS = [
  ["_rpm_per_s", "rpm/s"],
  ["_nms_per_rad", "Nm·s/rad"],
  ["_kgm2", "kg·m²"],
  ["_rpm", "rpm"],
  ["_nm", "Nm"],
  ["_deg", "deg"],
  ["_kpa", "kPa"],
  ["_hz", "Hz"],
  ["_a", "A"],
  ["_v", "V"],
  ["_s", "s"],
];
const unitOf = (path) => (UNITS.find(([suffix]) => path.endsWith(suffix)) || [])[1];

/** `specs` completed from the schema of `kind`: min/max (exclusive where the schema says), default, unit, tooltip. */
export async function withSchema(kind, specs) {
  const [defs, meta] = await Promise.all([runSchemas(), api.meta()]);
  return specs.map((s) => {
    const prop = s.schema === false ? null : schemaAt(defs, kind, s.path, s.variant);
    if (!prop) return s;
    const leaf = nonNull(prop, defs) || {};
    const out = { ...s };
    if (["number", "int"].includes(s.type)) {
      Object.assign(out, numberBounds(leaf));
      // an integer beyond 2^53 - 1 is not exact in JavaScript (seeds allow 2^63 - 1)
      const cap = Math.min(
        s.limit ? (meta.limits[s.limit] ?? Infinity) : Infinity,
        s.type === "int" ? Number.MAX_SAFE_INTEGER : Infinity,
      );
      if (cap < (out.max ?? Infinity)) Object.assign(out, { max: cap, maxExclusive: false });
    }
    const dflt = prop.default !== undefined ? prop.default : leaf.default;
    const offered = s.type !== "select" || s.options.some(([v]) => String(v) === String(dflt)); // a page-only option list keeps its own start
    if (
      !("preset" in s) &&
      dflt !== undefined &&
      dflt !== null &&
      offered &&
      ["number", "int", "select", "checks"].includes(s.type)
    )
      out.value = dflt;
    if ("preset" in s) out.value = s.preset;
    if (!out.unit && unitOf(s.path)) out.unit = unitOf(s.path);
    const doc = prop.description || leaf.description;
    if (doc) out.title = doc; // the schema's description as the input's tooltip; visible help stays the page's
    if (s.help === "schema") out.help = doc || "";
    return out;
  });
}
