/* SPDX-License-Identifier: GPL-3.0-or-later
 *
 * pptbf_blender.comp -- compute entry point of the PPTBF GLSL library for Blender's `gpu` module
 * (addon/blender/gpu_glsl.py). No #version and no resource declarations here: the module declares
 * them through gpu.types.GPUShaderCreateInfo, so that Blender emits them for its backend (OpenGL,
 * Vulkan, Metal). The assembler replaces the marker line (pragma pptbf_lib) by glsl/pptbf_lib.glsl.
 *
 * Resources (gpu_glsl.py):
 *   uniform buffer  pptbf_block      PptbfBlock {vec4 p0..p7}: the 128-byte packed parameters
 *   sampler         pptbf_perm_tex   FLOAT_2D 1024x1 R32F: permutation table (exact integers)
 *   sampler         pptbf_noise_tex  FLOAT_2D 1024x1 R32F: noise table
 *   image           pptbf_out        RG32F, write-only: (value, random) of one band of rows
 *   push constants  pptbf_origin (ivec2, first pixel of the band), pptbf_size (ivec2, W x H),
 *                   pptbf_offset (vec2, pixel offset: 0 = the kernel's i/W, 0.5 = pixel centres)
 * Variants (#defines; their extra resources: glsl_params.blender_resources):
 *   PPTBF_POINTS    points mode: sampler pptbf_coords (FLOAT_2D RG32F), the (u, v) of a band of
 *                   points laid out as a pptbf_size image; texel (i, j) -> pptbf_out (i, j)
 *   PPTBF_CELLS     1: also the per-cell outputs: images pptbf_cell0 (RGBA32F, slot 3: id,
 *                   position x, y, cell uv x) and pptbf_cell1 (RG32F, slot 4: cell uv y, edge
 *                   distance), texel = the pptbf_out texel
 *   PPTBF_PERIODIC  1: the periodic mode; uniform buffer pptbf_period (PptbfPeriod {vec4
 *                   q0..q4}): slots 8 - 12 of glsl_params.pack(..., period)
 * The block does not go in push constants: it fills Blender's 128-byte limit by itself.
 * Blender's Python API uploads float textures only, hence R32F for the permutation.
 */

int pptbf_perm(int i)
{
  return int(texelFetch(pptbf_perm_tex, ivec2(i, 0), 0).r);
}

float pptbf_noise(int i)
{
  return texelFetch(pptbf_noise_tex, ivec2(i, 0), 0).r;
}

#pragma pptbf_lib

void main()
{
  ivec2 local = ivec2(gl_GlobalInvocationID.xy);
  ivec2 g = pptbf_origin + local;
  if (g.x >= pptbf_size.x || g.y >= pptbf_size.y) {
    return;
  }
#ifdef PPTBF_POINTS
  vec2 uv = texelFetch(pptbf_coords, local, 0).rg;
#else
  /* (i + 0) / W is bitwise the kernel's i / W; (i + 0.5) / W the numpy preview's centres. */
  vec2 uv = vec2((float(g.x) + pptbf_offset.x) / float(pptbf_size.x),
                 (float(g.y) + pptbf_offset.y) / float(pptbf_size.y));
#endif
  PptbfParams P = pptbf_params_unpack(pptbf_block.p0, pptbf_block.p1, pptbf_block.p2,
                                      pptbf_block.p3, pptbf_block.p4, pptbf_block.p5,
                                      pptbf_block.p6, pptbf_block.p7);
#if PPTBF_PERIODIC
  pptbf_period_unpack(P, pptbf_period.q0, pptbf_period.q1, pptbf_period.q2, pptbf_period.q3,
                      pptbf_period.q4);
#endif
  float value;
  float random;
#if PPTBF_CELLS
  vec4 cell0;
  vec2 cell1;
  pptbf_eval(uv, P, value, random, cell0, cell1);
  imageStore(pptbf_cell0, local, cell0);
  imageStore(pptbf_cell1, local, vec4(cell1, 0.0, 0.0));
#else
  pptbf_eval(uv, P, value, random);
#endif
  imageStore(pptbf_out, local, vec4(value, random, 0.0, 0.0));
}
