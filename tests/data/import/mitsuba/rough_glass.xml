<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="35"/>
        <transform name="to_world"><lookat origin="0, 1.2, 4.5" target="0, 0.5, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="32"/>
            <rfilter type="box"/></film>
    </sensor>
    <shape type="rectangle">
        <transform name="to_world"><scale value="4"/><translate z="-2.5"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.5, 0.5, 0.5"/></bsdf>
    </shape>
    <shape type="sphere"><point name="center" x="-0.6" y="0.55" z="0"/><float name="radius" value="0.55"/>
        <bsdf type="roughdielectric"><string name="distribution" value="ggx"/><float name="alpha" value="0.25"/>
            <float name="int_ior" value="1.5"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="0.7" y="0.45" z="0.2"/><float name="radius" value="0.45"/>
        <bsdf type="roughdielectric"><string name="distribution" value="ggx"/><float name="alpha" value="0.4"/>
            <float name="int_ior" value="1.33"/></bsdf></shape>
    <emitter type="point"><point name="position" x="-0.5" y="0.9" z="-1.6"/><rgb name="intensity" value="6, 5, 4"/></emitter>
    <emitter type="spot">
        <transform name="to_world"><lookat origin="1.2, 2.8, -1.5" target="0.5, 0.3, 0.2" up="0, 1, 0"/></transform>
        <rgb name="intensity" value="20, 22, 26"/><float name="cutoff_angle" value="30"/><float name="beam_width" value="22"/>
    </emitter>
    <emitter type="directional"><vector name="direction" x="0.3" y="-1" z="0.6"/><rgb name="irradiance" value="0.5, 0.5, 0.45"/></emitter>
    <emitter type="constant"><rgb name="radiance" value="0.03"/></emitter>
</scene>
