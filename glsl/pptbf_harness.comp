/* SPDX-License-Identifier: GPL-3.0-or-later
 *
 * pptbf_harness.comp -- compute-shader entry point of the PPTBF GLSL library for moderngl
 * (OpenGL 4.3+ core; used by addon/gpu_harness.py and the tests). No #version here: the assembler
 * prepends "#version 430" and replaces the marker line (pragma pptbf_lib) by glsl/pptbf_lib.glsl.
 *
 * One invocation per pixel (i, j) = uOrigin + gl_GlobalInvocationID.xy of a uSize.x x uSize.y
 * image: (u, v) = (i / W, j / H) exactly (no half-pixel offset), written to texel (i, j) of the
 * two r32f images (value, random value). Tables: two std430 storage buffers (int[1024] permutation,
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
  ivec2 g = uOrigin + ivec2(gl_GlobalInvocationID.xy);
  if (g.x >= uSize.x || g.y >= uSize.y) {
    return;
  }
  vec2 uv = vec2(float(g.x) / float(uSize.x), float(g.y) / float(uSize.y));
  PptbfParams P = pptbf_params_unpack(uParams[0], uParams[1], uParams[2], uParams[3],
                                      uParams[4], uParams[5], uParams[6], uParams[7]);
  float value;
  float random;
  pptbf_eval(uv, P, value, random);
  imageStore(uValue, g, vec4(value, 0.0, 0.0, 0.0));
  imageStore(uRandom, g, vec4(random, 0.0, 0.0, 0.0));
}
