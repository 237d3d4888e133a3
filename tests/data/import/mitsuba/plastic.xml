<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0, 1.6, 4.5" target="0, 0.5, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="48"/>
            <rfilter type="box"/></film>
    </sensor>
    <shape type="rectangle">
        <transform name="to_world"><scale value="4"/><rotate x="1" angle="-90"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.6, 0.55"/></bsdf>
    </shape>
    <shape type="sphere"><point name="center" x="-1.2" y="0.5" z="0.2"/><float name="radius" value="0.5"/>
        <bsdf type="plastic"><rgb name="diffuse_reflectance" value="0.7, 0.2, 0.1"/></bsdf></shape>
    <shape type="sphere"><point name="center" x="0" y="0.5" z="0.5"/><float name="radius" value="0.5"/>
        <bsdf type="plastic"><rgb name="diffuse_reflectance" value="0.1, 0.4, 0.8"/><float name="int_ior" value="1.7"/>
            <rgb name="specular_reflectance" value="0.9, 0.8, 0.6"/><boolean name="nonlinear" value="true"/></bsdf></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.6"/><translate x="1.2" y="0.7" z="-0.4"/></transform>
        <bsdf type="plastic"><texture type="bitmap" name="diffuse_reflectance"><string name="filename" value="textures/corners.png"/>
            <string name="filter_type" value="nearest"/></texture><boolean name="nonlinear" value="true"/></bsdf></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.45"/><rotate y="1" angle="-30"/><translate x="-0.3" y="1.4" z="-1"/></transform>
        <bsdf type="twosided"><bsdf type="plastic"><texture type="checkerboard" name="diffuse_reflectance">
            <rgb name="color0" value="0.9, 0.8, 0.1"/><rgb name="color1" value="0.1, 0.2, 0.3"/>
            <transform name="to_uv"><scale x="4" y="4"/></transform></texture></bsdf></bsdf></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.8"/><rotate x="1" angle="90"/><translate y="3"/></transform>
        <emitter type="area"><rgb name="radiance" value="8, 7.6, 7.2"/></emitter>
    </shape>
    <emitter type="point"><point name="position" x="2" y="2" z="3"/><rgb name="intensity" value="6, 6, 6"/></emitter>
    <emitter type="constant"><rgb name="radiance" value="0.15"/></emitter>
</scene>
