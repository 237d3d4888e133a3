<scene version="3.0.0">
    <default name="spp" value="32"/>
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world"><lookat origin="0, 2, 6" target="0, 0.5, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm"><integer name="width" value="160"/><integer name="height" value="120"/></film>
    </sensor>
    <bsdf type="twosided" id="floor"><bsdf type="diffuse"><rgb name="reflectance" value="0.6"/></bsdf></bsdf>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="-90"/><scale value="4"/></transform>
        <ref id="floor"/>
    </shape>
    <shape type="sphere"><point name="center" x="-1" y="0.6" z="0"/><float name="radius" value="0.6"/>
        <bsdf type="conductor"><string name="material" value="Au"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="1" y="0.6" z="0"/><float name="radius" value="0.6"/>
        <bsdf type="dielectric"/></shape>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="90"/><translate y="3"/></transform>
        <emitter type="area"><rgb name="radiance" value="6"/></emitter>
    </shape>
    <emitter type="constant"><rgb name="radiance" value="0.1"/></emitter>
</scene>
