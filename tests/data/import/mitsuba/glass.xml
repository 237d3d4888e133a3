<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0, 2, 5" target="0, 0.4, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="48"/>
            <rfilter type="tent"/></film>
    </sensor>

    <bsdf type="twosided" id="floor"><bsdf type="diffuse"><rgb name="reflectance" value="0.7"/></bsdf></bsdf>
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="-90"/><scale value="3"/></transform>
        <ref id="floor"/>
    </shape>
    <shape type="sphere"><point name="center" x="-0.8" y="0.6" z="0"/><float name="radius" value="0.6"/>
        <bsdf type="dielectric"><float name="int_ior" value="1.5"/><float name="ext_ior" value="1.0"/></bsdf></shape>
    <shape type="obj"><string name="filename" value="meshes/tetra.obj"/>
        <transform name="to_world"><scale value="0.6"/><rotate y="1" angle="30"/><translate x="0.9" y="0.02"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.8, 0.3, 0.1"/></bsdf></shape>
    <shape type="ply"><string name="filename" value="meshes/quad.ply"/>
        <transform name="to_world"><translate z="-1.5"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.2, 0.4, 0.8"/></bsdf></shape>
    <shape type="cube">
        <transform name="to_world"><scale value="0.3"/><translate x="0.1" y="0.32" z="1"/></transform>
        <bsdf type="dielectric"/></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.8"/><rotate x="1" angle="90"/><translate y="3"/></transform>
        <emitter type="area"><rgb name="radiance" value="12, 11, 9"/></emitter>
    </shape>
</scene>
