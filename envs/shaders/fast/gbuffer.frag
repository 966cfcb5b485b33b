#version 450
// s2r "fast" shader pack, fragment stage: base colour (or its texture), ambient light and up to
// three directional lights (Lambert diffuse + Cook-Torrance GGX specular driven by roughness /
// metallic / specular), gamma 2.2. No shadows, no image-based lighting, no point or
// spot lights: s2r scenes use directional lights only (domain_rand L3 draws 1-3 of them).
layout (constant_id = 0) const int NUM_DIRECTIONAL_LIGHTS = 0;
layout (constant_id = 1) const int NUM_DIRECTIONAL_LIGHT_SHADOWS = 0;
layout (constant_id = 2) const int NUM_POINT_LIGHTS = 0;
layout (constant_id = 3) const int NUM_POINT_LIGHT_SHADOWS = 0;
layout (constant_id = 4) const int NUM_SPOT_LIGHTS = 0;
layout (constant_id = 5) const int NUM_SPOT_LIGHT_SHADOWS = 0;
layout (constant_id = 6) const int NUM_TEXTURED_LIGHT_SHADOWS = 0;

layout(set = 0, binding = 0) uniform CameraBuffer {
  mat4 viewMatrix;
  mat4 projectionMatrix;
  mat4 viewMatrixInverse;
  mat4 projectionMatrixInverse;
  float width;
  float height;
} cameraBuffer;

layout(set = 1, binding = 0) uniform ObjectTransformBuffer {
  mat4 modelMatrix;
} objectTransformBuffer;

layout(set = 1, binding = 1) uniform ObjectDataBuffer {
  uvec4 segmentation;
  float transparency;
  int shadeFlat;
} objectDataBuffer;

layout(set = 2, binding = 0) uniform MaterialBuffer {
  vec4 emission;
  vec4 baseColor;
  float fresnel;
  float roughness;
  float metallic;
  float transmission;
  float ior;
  float transmissionRoughness;
  int textureMask;
  int padding1;
  vec4 textureTransforms[6];
} materialBuffer;

layout(set = 2, binding = 1) uniform sampler2D colorTexture;
layout(set = 2, binding = 2) uniform sampler2D roughnessTexture;
layout(set = 2, binding = 3) uniform sampler2D normalTexture;
layout(set = 2, binding = 4) uniform sampler2D metallicTexture;
layout(set = 2, binding = 5) uniform sampler2D emissionTexture;

struct PointLight { vec4 position; vec4 emission; };
struct DirectionalLight { vec4 direction; vec4 emission; };
struct SpotLight { vec4 position; vec4 direction; vec4 emission; };

layout(set = 3, binding = 0) uniform SceneBuffer {
  vec4 ambientLight;
  DirectionalLight directionalLights[3];
  SpotLight spotLights[10];
  PointLight pointLights[10];
  SpotLight texturedLights[1];
} sceneBuffer;

layout(location = 0) in vec4 inPosition;
layout(location = 1) in vec2 inUV;
layout(location = 2) in flat uvec4 inSegmentation;
layout(location = 3) in vec3 inNormal;

layout(location = 0) out vec4 outColor;
layout(location = 1) out ivec4 outPositionSegmentation;

void main() {
  vec4 albedo = materialBuffer.baseColor;
  if ((materialBuffer.textureMask & 1) != 0) {
    albedo = texture(colorTexture, inUV * materialBuffer.textureTransforms[0].zw + materialBuffer.textureTransforms[0].xy);
  }
  albedo.a *= 1.0 - objectDataBuffer.transparency;
  if (albedo.a == 0.0) {
    discard;
  }
  vec3 p = inPosition.xyz / inPosition.w;
  vec3 n = normalize(inNormal);
  if (objectDataBuffer.shadeFlat != 0) {
    n = -normalize(cross(dFdx(p), dFdy(p)));
  }
  vec3 v = -normalize(p);
  if (dot(n, v) < 0.0) {
    n = -n;  // back faces of thin geometry (markers, discs) are lit like their front
  }
  float metallic = materialBuffer.metallic;
  float rough = clamp(materialBuffer.roughness, 0.05, 1.0);
  vec3 diffuseColor = albedo.rgb * (1.0 - metallic);
  vec3 f0 = mix(vec3(materialBuffer.fresnel * 0.08), albedo.rgb, metallic);
  float alpha2 = rough * rough * rough * rough;       // GGX alpha = roughness^2
  float k = (rough + 1.0) * (rough + 1.0) / 8.0;      // Schlick-Smith visibility
  float nv = max(dot(n, v), 1e-4);

  vec3 color = materialBuffer.emission.rgb + sceneBuffer.ambientLight.rgb * albedo.rgb;
  for (int i = 0; i < NUM_DIRECTIONAL_LIGHTS; ++i) {
    // SAPIEN's light directions are unit vectors and the view matrix is rigid: no normalize
    vec3 l = -(mat3(cameraBuffer.viewMatrix) * sceneBuffer.directionalLights[i].direction.xyz);
    float nl = dot(n, l);
    if (nl <= 0.0) {
      continue;
    }
    vec3 h = normalize(l + v);
    float nh = max(dot(n, h), 0.0);
    float dd = nh * nh * (alpha2 - 1.0) + 1.0;
    float d = alpha2 / (3.14159265 * dd * dd);
    float g = (nl / (nl * (1.0 - k) + k)) * (nv / (nv * (1.0 - k) + k));
    float m = 1.0 - max(dot(v, h), 0.0);  // Schlick's (1 - v.h)^5 as products: pow is exp2(log2) here
    float m2 = m * m;
    vec3 f = f0 + (1.0 - f0) * (m2 * m2 * m);
    vec3 spec = d * g * f / (4.0 * nl * nv);
    color += sceneBuffer.directionalLights[i].emission.rgb * nl * (diffuseColor / 3.14159265 + spec);
  }
  outColor = vec4(clamp(pow(color, vec3(1.0 / 2.2)), vec3(0.0), vec3(1.0)), albedo.a);
  outPositionSegmentation = ivec4(ivec3(inPosition.xyz / inPosition.w * 1000.0), int(inSegmentation[1]));
}
