<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world"><lookat origin="0, 1.5, 5" target="0, 0.5, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="48"/>
            <rfilter type="box"/></film>
    </sensor>

    <bsdf type="diffuse" id="floor"><rgb name="reflectance" value="0.5, 0.5, 0.45"/></bsdf>
    <shape type="rectangle">
        <transform name="to_world"><scale value="4"/><rotate x="1" angle="-90"/></transform>
        <ref id="floor"/>
    </shape>
    <shape type="sphere"><point name="center" x="-1.1" y="0.6" z="0"/><float name="radius" value="0.6"/>
        <bsdf type="conductor"><string name="material" value="Au"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="0.3" y="0.5" z="0.5"/><float name="radius" value="0.5"/>
        <bsdf type="conductor"><rgb name="eta" value="0.2, 0.9, 1.1"/><rgb name="k" value="3.9, 2.4, 2.1"/></bsdf></shape>
    <shape type="sphere">
        <transform name="to_world"><scale value="0.45"/><translate x="1.4" y="0.45" z="-0.3"/></transform>
        <bsdf type="conductor"/></shape>
    <emitter type="point"><point name="position" x="2" y="4" z="3"/><rgb name="intensity" value="30"/></emitter>
    <emitter type="constant"><rgb name="radiance" value="0.3, 0.35, 0.4"/></emitter>
</scene>
