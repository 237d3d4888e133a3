<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="thinlens">
        <float name="fov" value="40"/><float name="aperture_radius" value="0.02"/><float name="focus_distance" value="4.6"/>
        <transform name="to_world"><lookat origin="0, 1.6, 4.5" target="0, 0.4, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="32"/>
            <rfilter type="mitchell"/></film>
    </sensor>
    <bsdf type="diffuse" id="floor"><rgb name="reflectance" value="0.6, 0.6, 0.55"/></bsdf>
    <shape type="rectangle">
        <transform name="to_world"><scale value="4"/><rotate x="1" angle="-90"/></transform>
        <ref id="floor"/>
    </shape>
    <shape type="sphere"><point name="center" x="-1.2" y="0.5" z="0"/><float name="radius" value="0.5"/>
        <bsdf type="roughconductor"><string name="material" value="Cu"/><string name="distribution" value="ggx"/>
            <float name="alpha" value="0.2"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="0.2" y="0.5" z="0.1"/><float name="radius" value="0.5"/>
        <bsdf type="roughconductor"><rgb name="eta" value="0.2, 0.9, 1.1"/><rgb name="k" value="3.9, 2.4, 2.1"/>
            <string name="distribution" value="ggx"/><float name="alpha" value="0.35"/></bsdf></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale x="0.5" y="0.4"/><rotate y="1" angle="20"/><translate x="0.6" y="0.4" z="1.4"/></transform>
        <bsdf type="thindielectric"/></shape>
    <emitter type="spot">
        <transform name="to_world"><lookat origin="1.5, 3.5, 2" target="0, 0, 0" up="0, 1, 0"/></transform>
        <rgb name="intensity" value="40, 36, 30"/><float name="cutoff_angle" value="35"/><float name="beam_width" value="25"/>
    </emitter>
    <emitter type="directional"><vector name="direction" x="-0.4" y="-1" z="-0.3"/><rgb name="irradiance" value="0.8, 0.85, 1"/></emitter>
    <emitter type="constant"><rgb name="radiance" value="0.1"/></emitter>
</scene>
