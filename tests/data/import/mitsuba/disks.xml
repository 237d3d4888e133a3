<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="6"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world"><lookat origin="0, 2.2, 4" target="0, 0.4, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="32"/>
            <rfilter type="box"/></film>
    </sensor>
    <shape type="rectangle">
        <transform name="to_world"><scale value="4"/><rotate x="1" angle="-90"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.5, 0.5, 0.5"/></bsdf>
    </shape>
    <shape type="disk">
        <transform name="to_world"><scale value="0.7"/><rotate z="1" angle="30"/><rotate x="1" angle="-60"/>
            <translate x="-0.9" y="0.7" z="0"/></transform>
        <bsdf type="diffuse"><texture type="checkerboard" name="reflectance">
            <rgb name="color0" value="0.8, 0.1, 0.1"/><rgb name="color1" value="0.1, 0.2, 0.8"/>
            <transform name="to_uv"><scale x="2" y="3"/></transform></texture></bsdf>
    </shape>
    <shape type="disk">
        <boolean name="flip_normals" value="true"/>
        <transform name="to_world"><scale x="0.9" y="0.5" z="1"/><rotate x="1" angle="-90"/><translate y="2.5"/></transform>
        <emitter type="area"><rgb name="radiance" value="8, 7.5, 7"/></emitter>
    </shape>
    <shape type="disk">
        <transform name="to_world"><scale value="0.45"/><rotate x="1" angle="-20"/><translate x="-0.1" y="1.2" z="-1"/></transform>
        <bsdf type="diffuse"><texture type="bitmap" name="reflectance">
            <string name="filename" value="textures/corners.png"/><string name="filter_type" value="nearest"/>
            <transform name="to_uv"><scale x="1" y="2"/></transform></texture></bsdf>
    </shape>
    <shape type="ply">
        <string name="filename" value="meshes/colorquad.ply"/>
        <bsdf type="diffuse"><texture type="mesh_attribute" name="reflectance">
            <string name="name" value="vertex_color"/></texture></bsdf>
    </shape>
    <emitter type="constant"><rgb name="radiance" value="0.2"/></emitter>
</scene>
