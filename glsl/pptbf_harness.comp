/* SPDX-License-Identifier: GPL-3.0-or-later
 *
 * pptbf_harness.comp -- compute-shader entry point of the PPTBF GLSL library for moderngl
 * (OpenGL 4.3+ core; used by addon/gpu_harness.py and the tests). No #version here: the assembler
 * prepends "#version 430" and replaces the marker line (pragma pptbf_lib) by glsl/pptbf_lib.glsl.
 *
 * Grid mode (uPoints = 0): one invocation per pixel (i, j) = uOrigin + gl_GlobalInvocationID.xy
 * of a uSize.x x uSize.y image, (u, v) = ((i + uOffset.x) / W, (j + uOffset.y) / H) (offset 0:
 * exactly the kernel's i / W; bitwise core.evaluators.grid_coords), written to texel
 * (i, j) - uOrigin of the two r32f images of the band (value, random value).
 * Points mode (uPoints = n > 0): invocation k (row-major over the dispatch) evaluates the
 * coordinates pptbf_coords[k], k < n, into pptbf_results[k] = (value, random). One program does
 * both (one call site of pptbf_eval: no second compile for the supersamples of mask_aa).
 * PPTBF_CELLS 1: also the per-cell outputs (cell0, cell1 of pptbf_eval): grid mode into the
 * rgba32f / rg32f images uCell0, uCell1 (bindings 2, 3), points mode into pptbf_cell_results[2k],
 * [2k + 1] = cell0, (cell1, 0, 0) (binding 4).
 * PPTBF_PERIODIC 1: the periodic mode, the period in uPeriod (glsl_params.pack(..., period)). Tables: two std430 storage buffers (int[1024] permutation,
 * float[1024] noise), or, with PPTBF_TABLES_TEXTURE defined, 1024 x 1 textures (R32I, R32F) read
 * with texelFetch (the reference kernel's way; same values, slower on llvmpipe). Parameters: the
 * packed block of addon/core/glsl_params.py. Explicit bindings and locations, so that the same
 * source is also valid GLSL for SPIR-V (glslangValidator -G).
 */
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(r32f, binding = 0) uniform writeonly image2D uValue;
layout(r32f, binding = 1) uniform writeonly image2D uRandom;
#ifdef PPTBF_TABLES_TEXTURE
layout(binding = 0) uniform isampler2D uPermTex;
layout(binding = 1) uniform sampler2D uNoiseTex;
#else
layout(std430, binding = 0) readonly buffer PptbfPermBuf { int pptbf_perm_tab[1024]; };
layout(std430, binding = 1) readonly buffer PptbfNoiseBuf { float pptbf_noise_tab[1024]; };
#endif

layout(location = 0) uniform vec4 uParams[8]; /* the packed block, addon/core/glsl_params.py */
layout(location = 8) uniform ivec2 uOrigin;   /* pixel offset of this dispatch */
layout(location = 9) uniform ivec2 uSize;     /* image size W, H */
layout(location = 10) uniform vec2 uOffset;   /* pixel offset: 0 (i / W) or 0.5 (centres) */
layout(location = 11) uniform int uPoints;    /* 0: grid mode; n > 0: points mode, n points */
#if PPTBF_PERIODIC
layout(location = 12) uniform vec4 uPeriod[5]; /* slots 8 - 12 of the packed block */
#endif
layout(std430, binding = 2) readonly buffer PptbfCoordBuf { vec2 pptbf_coords[]; };
layout(std430, binding = 3) writeonly buffer PptbfResultBuf { vec2 pptbf_results[]; };
#if defined(PPTBF_CELLS) && PPTBF_CELLS
layout(rgba32f, binding = 2) uniform writeonly image2D uCell0;
layout(rg32f, binding = 3) uniform writeonly image2D uCell1;
layout(std430, binding = 4) writeonly buffer PptbfCellBuf { vec4 pptbf_cell_results[]; };
#endif

#ifdef PPTBF_TABLES_TEXTURE
int pptbf_perm(int i)
{
  return texelFetch(uPermTex, ivec2(i, 0), 0).r;
}

float pptbf_noise(int i)
{
  return texelFetch(uNoiseTex, ivec2(i, 0), 0).r;
}
#else
int pptbf_perm(int i)
{
  return pptbf_perm_tab[i];
}

float pptbf_noise(int i)
{
  return pptbf_noise_tab[i];
}
#endif

#pragma pptbf_lib

void main()
{
  ivec2 local = ivec2(gl_GlobalInvocationID.xy);
  ivec2 g = uOrigin + local;
  uint k = gl_GlobalInvocationID.y * (gl_NumWorkGroups.x * 8u) + gl_GlobalInvocationID.x;
  bool points = uPoints > 0;
  vec2 uv;
  if (points) {
    if (k >= uint(uPoints)) {
      return;
    }
    uv = pptbf_coords[k];
  }
  else {
    if (g.x >= uSize.x || g.y >= uSize.y) {
      return;
    }
    uv = vec2((float(g.x) + uOffset.x) / float(uSize.x), (float(g.y) + uOffset.y) / float(uSize.y));
  }
  PptbfParams P = pptbf_params_unpack(uParams[0], uParams[1], uParams[2], uParams[3],
                                      uParams[4], uParams[5], uParams[6], uParams[7]);
#if PPTBF_PERIODIC
  pptbf_period_unpack(P, uPeriod[0], uPeriod[1], uPeriod[2], uPeriod[3], uPeriod[4]);
#endif
  float value;
  float random;
#if PPTBF_CELLS
  vec4 cell0;
  vec2 cell1;
  pptbf_eval(uv, P, value, random, cell0, cell1);
  if (points) {
    pptbf_cell_results[2u * k] = cell0;
    pptbf_cell_results[2u * k + 1u] = vec4(cell1, 0.0, 0.0);
  }
  else {
    imageStore(uCell0, local, cell0);
    imageStore(uCell1, local, vec4(cell1, 0.0, 0.0));
  }
#else
  pptbf_eval(uv, P, value, random);
#endif
  if (points) {
    pptbf_results[k] = vec2(value, random);
  }
  else {
    imageStore(uValue, local, vec4(value, 0.0, 0.0, 0.0));
    imageStore(uRandom, local, vec4(random, 0.0, 0.0, 0.0));
  }
}
