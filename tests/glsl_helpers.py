# SPDX-License-Identifier: GPL-3.0-or-later
"""The Blender gpu-module entry written out for glslang: what GPUShaderCreateInfo declares
for it (``glsl_params.blender_resources``) as GLSL, OpenGL (bindings, uniform locations)
or Vulkan (a push-constant block)."""
from __future__ import annotations

GLSL_TYPES = {"FLOAT_2D": "sampler2D", "IVEC2": "ivec2", "VEC2": "vec2", "RG32F": "rg32f",
              "RGBA32F": "rgba32f"}
SAMPLER_BINDING, IMAGE_BINDING = 2, 6     # first binding of each kind (after the UBOs)


def blender_declarations(typedef: str, resources, vulkan: bool) -> str:
    """The declarations of ``resources`` (kind, *arguments) after ``typedef``."""
    from addon.core import glsl_params as gp
    s0 = "set = 0, " if vulkan else ""
    lines = [typedef, "layout(local_size_x = %d, local_size_y = %d, local_size_z = %d) in;"
             % gp.BLENDER_LOCAL_SIZE]
    push = []
    for kind, *a in resources:
        if kind == "uniform_buf":
            lines.append(f"layout({s0}binding = {a[0]}, std140) uniform {a[1]}_ubo "
                         f"{{ {a[1]} {a[2]}; }};")
        elif kind == "sampler":
            lines.append(f"layout({s0}binding = {SAMPLER_BINDING + a[0]}) "
                         f"uniform {GLSL_TYPES[a[1]]} {a[2]};")
        elif kind == "image":
            lines.append(f"layout({s0}binding = {IMAGE_BINDING + a[0]}, {GLSL_TYPES[a[1]]}) "
                         f"uniform writeonly image2D {a[3]};")
        else:
            push.append((GLSL_TYPES[a[0]], a[1]))
    if vulkan:
        lines.append("layout(push_constant) uniform PushBlock { "
                     + " ".join(f"{t} _{n};" for t, n in push) + " } pc;")
        lines += [f"#define {n} pc._{n}" for _t, n in push]
    else:
        lines += [f"layout(location = {10 + k}) uniform {t} {n};" for k, (t, n) in enumerate(push)]
    return "\n".join(lines) + "\n"


def blender_entry_source(typedef: str, resources, defines: dict, vulkan: bool) -> str:
    """glsl/pptbf_blender.comp with those declarations and ``defines``, assembled."""
    from addon import gpu_harness
    entry = blender_declarations(typedef, resources, vulkan) + gpu_harness._read("pptbf_blender.comp")
    return gpu_harness.assemble(entry, defines, version="#version 450" if vulkan else "#version 430")
