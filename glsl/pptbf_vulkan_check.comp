/* SPDX-License-Identifier: GPL-3.0-or-later
 *
 * Test-only Vulkan-style entry point of glsl/pptbf_lib.glsl (checked with
 * glslangValidator -V --target-env vulkan1.0): explicit descriptor sets and bindings, the packed
 * parameters (8 vec4 = 128 bytes) as a push-constant block, the tables as storage buffers. The
 * assembler prepends "#version 450" and replaces the marker line (pragma pptbf_lib) by the library.
 */
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(set = 0, binding = 0, r32f) uniform writeonly image2D uValue;
layout(set = 0, binding = 1, r32f) uniform writeonly image2D uRandom;
layout(set = 0, binding = 2, std430) readonly buffer PptbfPermBuf { int pptbf_perm_tab[1024]; };
layout(set = 0, binding = 3, std430) readonly buffer PptbfNoiseBuf { float pptbf_noise_tab[1024]; };

layout(push_constant) uniform PptbfPush {
  vec4 p[8]; /* the packed block of addon/core/glsl_params.py: exactly 128 bytes */
} pc;

int pptbf_perm(int i)
{
  return pptbf_perm_tab[i];
}

float pptbf_noise(int i)
{
  return pptbf_noise_tab[i];
}

#pragma pptbf_lib

void main()
{
  ivec2 g = ivec2(gl_GlobalInvocationID.xy);
  ivec2 size = imageSize(uValue);
  if (g.x >= size.x || g.y >= size.y) {
    return;
  }
  vec2 uv = vec2(float(g.x) / float(size.x), float(g.y) / float(size.y));
  PptbfParams P = pptbf_params_unpack(pc.p[0], pc.p[1], pc.p[2], pc.p[3], pc.p[4], pc.p[5],
                                      pc.p[6], pc.p[7]);
  float value;
  float random;
  pptbf_eval(uv, P, value, random);
  imageStore(uValue, g, vec4(value, 0.0, 0.0, 0.0));
  imageStore(uRandom, g, vec4(random, 0.0, 0.0, 0.0));
}
