// One pass, three targets: lit colour, depth along the camera's forward axis in metres, and
// the instance id (scene object index + 1, 0 for the room and background).

struct Globals {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,
    forward: vec4<f32>,
    // xyz: unit direction towards the light; w: its intensity.
    light: vec4<f32>,
    // rgb: ambient colour.
    ambient: vec4<f32>,
};

@group(0) @binding(0) var<uniform> g: Globals;

struct VIn {
    @location(0) pos: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
    // Instance: a rigid transform (rotation columns and translation), tint and id.
    @location(3) c0: vec4<f32>,
    @location(4) c1: vec4<f32>,
    @location(5) c2: vec4<f32>,
    @location(6) tint: vec4<f32>,
    @location(7) id: u32,
};

struct VOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
    @location(3) @interpolate(flat) id: u32,
    // 1 for surfaces, 0 for contact shadows (black, blended by the colour's alpha).
    @location(4) @interpolate(flat) surface: f32,
};

@vertex
fn vs(v: VIn) -> VOut {
    let m = mat3x3<f32>(v.c0.xyz, v.c1.xyz, v.c2.xyz);
    let t = vec3<f32>(v.c0.w, v.c1.w, v.c2.w);
    let world = m * v.pos + t;
    var out: VOut;
    out.clip = g.view_proj * vec4<f32>(world, 1.0);
    out.world = world;
    out.normal = m * v.normal;
    out.color = vec4<f32>(v.color.rgb * v.tint.rgb, v.color.a);
    out.id = v.id;
    out.surface = v.tint.a;
    return out;
}

struct FOut {
    @location(0) color: vec4<f32>,
    @location(1) depth: u32,
    @location(2) id: u32,
};

@fragment
fn fs(f: VOut) -> FOut {
    var n = normalize(f.normal);
    let to_eye = g.eye.xyz - f.world;
    // Two-sided lighting: back faces (thin decals, open rims) are lit from the viewer's side.
    if (dot(n, to_eye) < 0.0) {
        n = -n;
    }
    let l = g.light.xyz;
    let diffuse = max(dot(n, l), 0.0) * g.light.w;
    // A soft sky term so faces turned from the light keep some shape.
    let sky = 0.15 * (0.5 + 0.5 * n.z);
    let lit = f.color.rgb * (g.ambient.rgb + vec3<f32>(diffuse + sky));
    let rgb = mix(f.color.rgb, lit, f.color.a);
    var out: FOut;
    out.color = vec4<f32>(clamp(rgb, vec3<f32>(0.0), vec3<f32>(1.0)), 1.0);
    if (f.surface < 0.5) {
        out.color = vec4<f32>(0.0, 0.0, 0.0, f.color.a);
    }
    out.depth = bitcast<u32>(dot(f.world - g.eye.xyz, g.forward.xyz));
    out.id = f.id;
    return out;
}

// The mask-only pipeline of the "alone" atlas: each object drawn by itself into its own tile.
@fragment
fn fs_mask(f: VOut) -> @location(0) u32 {
    return f.id;
}
